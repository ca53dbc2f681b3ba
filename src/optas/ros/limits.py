"""Bounds on what the ROS nodes take from the graph: configuration files and message sizes.

A request to the host names a configuration file the host reads; a topic
delivers whatever a publisher sends. Both come from anyone on the graph, so
both are bounded before they are used:

- a configuration is plain YAML (``yaml.SafeLoader``: no tag constructs an
  object) of at most :attr:`Limits.config_bytes` bytes, nested at most
  :attr:`Limits.config_depth` deep and at most :attr:`Limits.config_nodes`
  values once its aliases are expanded (a few lines of anchors can stand for
  billions of values);
- a message with an array longer than :attr:`Limits.msg_array` entries, or a
  byte array or string longer than :attr:`Limits.msg_bytes` bytes, is dropped
  before the manager's callback sees it.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional

from ..exceptions import InputLimitError

#: Element types whose arrays genpy gives as ``bytes``; they are bounded in bytes, not entries.
_BYTE_TYPES = ("uint8", "char", "byte", "int8")


@dataclass(frozen=True)
class Limits:
    """The bounds (defaults: far above any real configuration or joint state, far below harm)."""

    #: largest configuration file, bytes
    config_bytes: int = 64 << 10  # pure-Python YAML takes seconds per MB, holding the GIL: keep it small
    #: most values in a configuration, aliases expanded
    config_nodes: int = 100_000
    #: deepest nesting of a configuration
    config_depth: int = 64
    #: longest array of a message (entries)
    msg_array: int = 100_000
    #: longest byte array or string of a message (bytes)
    msg_bytes: int = 16 << 20
    #: fastest controller rate a request may ask for (Hz)
    max_hz: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("config_bytes", "config_nodes", "config_depth", "msg_array", "msg_bytes", "max_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"limit {name} must be positive, got {getattr(self, name)!r}")


# ------------------------------------------------------------------ YAML


def _bounded_loader(limits: Limits, path: str):
    import yaml

    class BoundedSafeLoader(yaml.SafeLoader):
        """``yaml.SafeLoader`` that stops composing past the depth bound (before Python's recursion limit)."""

        depth = 0

        def compose_node(self, parent, index):
            self.depth += 1
            try:
                if self.depth > limits.config_depth:
                    raise InputLimitError(f"{path}: nested deeper than {limits.config_depth} levels; refused")
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

    return BoundedSafeLoader


def _expanded_size(root: Any, limit: int, path: str) -> int:
    """Number of values in the composed YAML graph ``root`` with every alias expanded, refusing cycles and excess."""
    import yaml

    sizes: Dict[int, int] = {}
    on_path = set()

    def size(node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in on_path:
            raise InputLimitError(f"{path}: an alias refers to a value that contains it (an endless structure); "
                                  "refused")
        on_path.add(key)
        n = 1
        if isinstance(node, yaml.SequenceNode):
            children = node.value
        elif isinstance(node, yaml.MappingNode):
            children = [x for kv in node.value for x in kv]
        else:
            children = []
        for child in children:
            n += size(child)
            if n > limit:
                raise InputLimitError(f"{path}: more than {limit} values once its aliases are expanded; refused")
        on_path.discard(key)
        sizes[key] = n
        return n

    return size(root)


def read_config(path: str, limits: Limits = Limits()) -> Dict[str, Any]:
    """Read the YAML configuration ``path`` within ``limits``; ``{}`` for an empty file.

    Raises:
        FileNotFoundError: no such regular file.
        InputLimitError: the file, its nesting or its expanded size exceeds the limits.
        ValueError: not plain YAML (a tag that would construct an object, a syntax error),
            or the top level is not a mapping.
    """
    import yaml

    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))  # a FIFO must not block the host
    except FileNotFoundError:
        raise FileNotFoundError(f"manager configuration file not found: {path}") from None
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise FileNotFoundError(f"manager configuration {path} is not a regular file")
        if st.st_size > limits.config_bytes:
            raise InputLimitError(f"{path}: {st.st_size} bytes, more than the {limits.config_bytes} bytes a "
                                  "configuration may have; refused")
        data = f.read(limits.config_bytes + 1)
    if len(data) > limits.config_bytes:  # grew after the check
        raise InputLimitError(f"{path}: more than {limits.config_bytes} bytes; refused")
    loader = _bounded_loader(limits, path)(data)
    try:
        try:
            node = loader.get_single_node()
            if node is None:
                return {}
            _expanded_size(node, limits.config_nodes, path)
            config = loader.construct_document(node)
        except yaml.constructor.ConstructorError as e:
            raise ValueError(f"{path}: refused: {e.problem} — only plain YAML is read (yaml.safe_load), "
                             "no tag may construct an object") from None
        except yaml.YAMLError as e:
            raise ValueError(f"{path}: not valid YAML: {e}") from None
        except RecursionError:
            raise InputLimitError(f"{path}: nested too deeply to read; refused") from None
    finally:
        loader.dispose()
    if config is None:
        return {}
    if not isinstance(config, dict):
        raise ValueError(f"{path}: the top level of a manager configuration must be a mapping, "
                         f"got {type(config).__name__}")
    return config


# -------------------------------------------------------------- messages


def oversize_fields(msg: Any, limits: Limits, prefix: str = "", depth: int = 0) -> List[str]:
    """``"field: N entries"`` for every array or string of a ROS message over the limits (nested messages too)."""
    bad: List[str] = []
    slots = getattr(msg, "__slots__", None)
    types = getattr(msg, "_slot_types", None)
    if not slots or not types or depth > 8:
        return bad
    for name, typ in zip(slots, types):
        value = getattr(msg, name, None)
        label = f"{prefix}{name}"
        if value is None:
            continue
        base = typ.split("[")[0]
        if "[" in typ:
            n = len(value)
            if base in _BYTE_TYPES:
                if n > limits.msg_bytes:
                    bad.append(f"{label}: {n} bytes (at most {limits.msg_bytes})")
            elif n > limits.msg_array:
                bad.append(f"{label}: {n} entries (at most {limits.msg_array})")
            elif base == "string":
                long = [i for i, s in enumerate(value) if len(s) > limits.msg_bytes]
                if long:
                    bad.append(f"{label}[{long[0]}]: {len(value[long[0]])} characters (at most {limits.msg_bytes})")
            elif n and hasattr(value[0], "__slots__"):
                for i, item in enumerate(value):
                    bad += oversize_fields(item, limits, f"{label}[{i}].", depth + 1)
        elif base == "string":
            if len(value) > limits.msg_bytes:
                bad.append(f"{label}: {len(value)} characters (at most {limits.msg_bytes})")
        elif hasattr(value, "__slots__") and hasattr(value, "_slot_types"):
            bad += oversize_fields(value, limits, f"{label}.", depth + 1)
    return bad


class BoundedROS:
    """``rospy`` as a hosted manager sees it: the same module, but its subscribers drop oversize messages.

    Each dropped message is reported to ``on_reject(topic, why)`` and never
    reaches the manager's callback.

    Args:
        rospy: the ``rospy`` module.
        limits: the message bounds.
        on_reject: called with the topic name (as the manager gave it) and the oversize fields.
    """

    def __init__(self, rospy: Any, limits: Limits, on_reject: Callable[[str, str], None]):
        self._rospy = rospy
        self._limits = limits
        self._on_reject = on_reject

    def __getattr__(self, name: str) -> Any:
        return getattr(self._rospy, name)

    def Subscriber(self, name: str, data_class: Any, callback: Optional[Callable] = None, *args, **kwargs) -> Any:  # noqa: N802 - rospy's name
        """``rospy.Subscriber`` whose ``callback`` only sees messages within the limits."""
        if callback is not None:
            callback = self._guard(name, callback)
        return self._rospy.Subscriber(name, data_class, callback, *args, **kwargs)

    def _guard(self, topic: str, callback: Callable) -> Callable:
        limits, on_reject = self._limits, self._on_reject

        def guarded(msg, *extra):
            bad = oversize_fields(msg, limits)
            if bad:
                on_reject(topic, ", ".join(bad[:3]))
                return None
            return callback(msg, *extra)

        return guarded
