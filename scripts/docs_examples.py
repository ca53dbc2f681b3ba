#!/usr/bin/env python3
"""Run every example (``--quick``) and write one documentation page per example, with its plots.

    python scripts/docs_examples.py docs/generated     # what `make docs` runs

For each example in ``optas.examples.EXAMPLES`` this writes
``OUT/examples/NAME.md`` (the module's docstring, how to run it, the figures
``run()`` returned) and the PNG files the run wrote, next to it, plus
``OUT/examples/index.md`` listing them all. The pages are generated, never
committed (``docs/generated/`` is git-ignored): the plots always show what
the code does now. An example that fails stops the build (exit 1).
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import shutil
import sys
import time
from pathlib import Path
from typing import List, Optional, Sequence


def _metrics_table(metrics: dict) -> List[str]:
    rows = []
    for key, value in metrics.items():
        if key.startswith("_") or key in ("files", "view"):
            continue
        if isinstance(value, bool) or isinstance(value, (int, str)):
            rows.append(f"| `{key}` | {value} |")
        elif isinstance(value, float):
            rows.append(f"| `{key}` | {value:.6g} |")
    if not rows:
        return []
    return ["| figure | value |", "| --- | --- |", *rows, ""]


def _docstring(module) -> List[str]:
    """The module docstring as Markdown: its indented command block becomes a fenced block."""
    lines, out, block = (inspect.getdoc(module) or "").splitlines(), [], False
    for line in lines[1:]:
        indented = line.startswith("    ")
        if indented and not block:
            out.append("```")
            block = True
        elif block and not indented and line.strip():
            out.append("```")
            block = False
        out.append(line[4:] if indented else line)
    if block:
        out.append("```")
    return out


def write_page(name: str, description: str, out_dir: Path) -> float:
    """Run example ``name`` into ``out_dir/name/`` and write ``out_dir/name.md``; return seconds taken."""
    module = importlib.import_module(f"optas.examples.{name}")
    plots = out_dir / name
    if plots.exists():
        shutil.rmtree(plots)
    plots.mkdir(parents=True)
    t0 = time.perf_counter()
    metrics = module.run(quick=True, out=str(plots))
    seconds = time.perf_counter() - t0
    title = (inspect.getdoc(module) or name).splitlines()[0].rstrip(".")
    page = [f"# {name}", "", f"*{description}*", "", title + ".", "", *_docstring(module), "",
            "## Run it", "", "```", f"optas demo {name}            # or: python -m optas.examples.{name}",
            f"optas demo {name} --quick    # the shortened run shown here", "```", "",
            "## Results of the shortened run", "", *_metrics_table(metrics)]
    images = sorted(p for p in plots.rglob("*.png"))
    for image in images:
        page += [f"![{image.stem}]({name}/{image.relative_to(plots).as_posix()})", ""]
    if not images:
        page += ["This example writes no plot.", ""]
    (out_dir / f"{name}.md").write_text("\n".join(page))
    return seconds


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for the generated pages (docs/generated)")
    parser.add_argument("--only", nargs="*", default=None, help="just these examples")
    args = parser.parse_args(argv)
    from optas.examples import EXAMPLES

    out_dir = args.out / "examples"
    out_dir.mkdir(parents=True, exist_ok=True)
    names = [n for n in EXAMPLES if args.only is None or n in args.only]
    index = ["# Examples", "",
             "Each example is a module of the package, `optas.examples.NAME`: `optas demo NAME` runs it",
             "from any directory, `--quick` shortens it, `--out DIR` chooses where its plots go and `--gui`",
             "opens windows. The pages below were made by running each one with `--quick` while these",
             "pages were built, so their plots show what the code does now.", "",
             "| example | what it shows |", "| --- | --- |"]
    for name in names:
        seconds = write_page(name, EXAMPLES[name], out_dir)
        print(f"  {name}: {seconds:.1f} s", flush=True)
        index.append(f"| [{name}]({name}.md) | {EXAMPLES[name]} |")
    (out_dir / "index.md").write_text("\n".join(index) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
