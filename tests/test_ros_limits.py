"""optas.ros.limits: configuration files and messages from the ROS graph are read within bounds.

In this process (no ROS graph needed); the host's use of them, and the
subscribers that drop oversize messages, on a real roscore in tests/test_ros.py.
"""

import os
import time

import pytest

try:
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import String
except ImportError as e:  # in CI a missing ROS is a failure, not a skip
    from optas.ros._common import INSTALL_HINT

    raise ImportError(f"{INSTALL_HINT} ({e})") from None

from optas.exceptions import InputLimitError
from optas.ros.limits import Limits, oversize_fields, read_config

#: nine levels of nine: 9**8 (43 million) strings once the aliases are expanded, in 600 bytes
BILLION_LAUGHS = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"{n}: &{n} [{', '.join([f'*{p}'] * 9)}]\n" for p, n in zip("abcdefg", "bcdefgh"))


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_plain_config_with_anchors_and_merge_keys_is_read(tmp_path):
    path = write(tmp_path, "ok.yaml", "base: &b {hz: 20, weight: 1}\nctrl:\n  <<: *b\n  weight: 2\nlist: [1, 2.5, x]\n")
    assert read_config(path) == {"base": {"hz": 20, "weight": 1}, "ctrl": {"hz": 20, "weight": 2},
                                 "list": [1, 2.5, "x"]}
    assert read_config(write(tmp_path, "empty.yaml", "")) == {}


def test_oversize_file_is_refused_before_it_is_parsed(tmp_path):
    limit = Limits().config_bytes
    path = write(tmp_path, "big.yaml", "k: [" + "1, " * (limit // 3) + "1]\n")
    t0 = time.perf_counter()
    with pytest.raises(InputLimitError, match=rf"{os.path.getsize(path)} bytes, more than the {limit} bytes"):
        read_config(path)
    assert time.perf_counter() - t0 < 0.5
    with pytest.raises(InputLimitError, match="more than the 10 bytes"):
        read_config(write(tmp_path, "small.yaml", "a: 12345678\n"), Limits(config_bytes=10))


def test_alias_bomb_is_refused_quickly(tmp_path):
    path = write(tmp_path, "bomb.yaml", BILLION_LAUGHS)
    assert os.path.getsize(path) < 1000
    t0 = time.perf_counter()
    with pytest.raises(InputLimitError, match="more than 100000 values once its aliases are expanded"):
        read_config(path)
    assert time.perf_counter() - t0 < 2.0


def test_recursive_alias_and_deep_nesting_are_refused(tmp_path):
    with pytest.raises(InputLimitError, match="contains it"):
        read_config(write(tmp_path, "rec.yaml", "x: &a [1, *a]\n"))
    with pytest.raises(InputLimitError, match="deeper than 64 levels"):
        read_config(write(tmp_path, "deep.yaml", "x: " + "[" * 20000 + "]" * 20000 + "\n"))
    assert read_config(write(tmp_path, "nested.yaml", "x: " + "[" * 60 + "1" + "]" * 60 + "\n"))["x"]


def test_tags_that_construct_objects_are_refused_and_never_run(tmp_path):
    marker = tmp_path / "marker"
    for i, tag in enumerate(("!!python/object/apply:os.system", "!!python/object/apply:subprocess.call")):
        path = write(tmp_path, f"tag{i}.yaml", f"x: {tag} [[touch, {marker}]]\n")
        with pytest.raises(ValueError, match=r"refused: could not determine a constructor for the tag .*python/object"):
            read_config(path)
    path = write(tmp_path, "name.yaml", "x: !!python/name:os.system\n")
    with pytest.raises(ValueError, match="no tag may construct an object"):
        read_config(path)
    assert not marker.exists()


def test_not_a_mapping_not_yaml_not_a_regular_file(tmp_path):
    with pytest.raises(ValueError, match="must be a mapping, got list"):
        read_config(write(tmp_path, "list.yaml", "[1, 2]\n"))
    with pytest.raises(ValueError, match="not valid YAML"):
        read_config(write(tmp_path, "bad.yaml", "a: [1, 2\n"))
    with pytest.raises(FileNotFoundError, match="not found"):
        read_config(str(tmp_path / "missing.yaml"))
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    t0 = time.perf_counter()
    with pytest.raises(FileNotFoundError, match="not a regular file"):
        read_config(str(fifo))  # and does not wait for a writer
    assert time.perf_counter() - t0 < 1.0


def test_limits_must_be_positive():
    with pytest.raises(ValueError, match="config_bytes must be positive"):
        Limits(config_bytes=0)
    with pytest.raises(ValueError, match="msg_array must be positive"):
        Limits(msg_array=-1)


def test_oversize_message_fields():
    limits = Limits(msg_array=100, msg_bytes=1000)
    assert oversize_fields(JointState(name=["a"] * 7, position=[0.0] * 7), limits) == []
    assert oversize_fields(JointState(position=[0.0] * 10**6), Limits()) == [
        "position: 1000000 entries (at most 100000)"]
    assert oversize_fields(JointState(name=["j"] * 101, effort=[0.0] * 101), limits) == [
        "name: 101 entries (at most 100)", "effort: 101 entries (at most 100)"]
    assert oversize_fields(JointState(name=["x" * 1001]), limits) == ["name[0]: 1001 characters (at most 1000)"]
    assert oversize_fields(String(data="x" * 1001), limits) == ["data: 1001 characters (at most 1000)"]
    assert oversize_fields(Image(data=b"\0" * 1000), limits) == []  # bytes are bounded in bytes, not entries
    assert oversize_fields(Image(data=b"\0" * 1001), limits) == ["data: 1001 bytes (at most 1000)"]
    big_frame = JointState()
    big_frame.header.frame_id = "f" * 1001
    assert oversize_fields(big_frame, limits) == ["header.frame_id: 1001 characters (at most 1000)"]

