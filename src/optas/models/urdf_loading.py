"""Reading robot descriptions: URDF files, URDF strings and xacro files."""

from __future__ import annotations

import contextlib
import io
import os
import xml.etree.ElementTree as ET
from typing import Any, Optional, Tuple

from ..exceptions import URDFError


@contextlib.contextmanager
def _quiet_stderr():
    # urdf_parser_py prints a line for every element it does not know (e.g. <transmission>).
    import sys

    old = sys.stderr
    sys.stderr = io.StringIO()
    try:
        yield sys.stderr
    finally:
        sys.stderr = old


def _parse(xml: str, source: str) -> Any:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as e:
        raise URDFError(f"{source}: malformed XML: {e}") from None
    from urdf_parser_py.urdf import URDF

    with _quiet_stderr() as err:
        try:
            return URDF.from_xml_string(xml)
        except Exception as e:  # urdf_parser_py raises bare exceptions on schema errors
            first_error = e
            detail = err.getvalue().strip().splitlines()
        # urdf_parser_py only knows the ROS-2 style <transmission>; older (ROS-1) ones, as in
        # the PR2 or xArm descriptions, make it fail although they play no part in kinematics
        # or dynamics. Retry without them before giving up.
        transmissions = [t for t in root.findall("transmission")]
        if transmissions:
            for t in transmissions:
                root.remove(t)
            try:
                return URDF.from_xml_string(ET.tostring(root, encoding="unicode"))
            except Exception:
                pass
    extra = f" ({detail[-1]})" if detail else ""
    raise URDFError(f"{source}: not a valid URDF robot description: {first_error}{extra}") from None


def xacro_to_urdf_string(xacro_filename: str) -> str:
    """Expand a xacro file into a URDF string."""
    try:
        import xacro
    except ImportError:
        raise ImportError(
            f"cannot read {xacro_filename!r}: the 'xacro' package is not installed; "
            "install it with `pip install xacro`"
        ) from None
    try:
        doc = xacro.process_file(xacro_filename)
    except Exception as e:
        raise URDFError(f"{xacro_filename}: xacro failed: {e}") from None
    xml: str = doc.toprettyxml(indent="  ")
    return xml


def load_urdf(urdf_filename: Optional[str], urdf_string: Optional[str],
              xacro_filename: Optional[str]) -> Tuple[Any, str, Optional[str]]:
    """Return ``(robot, source, dirname)`` for exactly one of the three inputs."""
    given = [x is not None for x in (urdf_filename, urdf_string, xacro_filename)]
    if sum(given) != 1:
        raise ValueError("give exactly one of urdf_filename, urdf_string or xacro_filename")
    if urdf_string is not None:
        return _parse(urdf_string, "<urdf_string>"), "<urdf_string>", None
    given_path = urdf_filename if urdf_filename is not None else xacro_filename
    assert given_path is not None  # exactly one of the three is given
    path = os.fspath(given_path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"robot description not found: {os.path.abspath(path)}")
    if xacro_filename is not None:
        xml = xacro_to_urdf_string(path)
    else:
        with open(path, encoding="utf-8") as f:
            xml = f.read()
    return _parse(xml, path), path, os.path.dirname(os.path.abspath(path))
