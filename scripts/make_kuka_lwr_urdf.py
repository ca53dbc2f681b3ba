#!/usr/bin/env python3
"""Write ``src/optas/robots/kuka_lwr.urdf``, the KUKA LWR 4 description optas ships, from a table.

The arm is the one the OpTaS paper's experiments use: seven revolute joints
alternating about z and ±y, with the segment lengths 0.31 m (base to
shoulder), 0.40 m (shoulder to elbow), 0.39 m (elbow to wrist) and 0.078 m
(wrist to flange) of the LWR 4 data sheet, its joint ranges (±170° for the
z joints, ±120° for the y joints) and joint speeds (110, 110, 130, 130, 130,
180, 180 °/s). The tool chain after the flange (adaptor, force-torque sensor,
end effector, sponge, ball tip) and the masses and inertias are those of the
description published with the paper, so that its scripts find the same
links (``lwr_arm_0_link`` … ``lwr_arm_7_link``, ``end_effector_ball``) at the
same places and ``rnea`` gives the same torques.

Geometry is primitives only (spheres, cylinders), so the file needs no mesh
files: the links' collision shapes double as their visuals.

    python scripts/make_kuka_lwr_urdf.py          # rewrite the shipped file
    python scripts/make_kuka_lwr_urdf.py --check  # exit 1 if the shipped file differs from the table
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

OUT = Path(__file__).resolve().parents[1] / "src" / "optas" / "robots" / "kuka_lwr.urdf"

Vec = Tuple[float, float, float]
PI = math.pi

MATERIALS: Dict[str, Tuple[float, float, float, float]] = {
    "DarkGrey": (0.3, 0.3, 0.3, 1.0),
    "Black": (0.0, 0.0, 0.0, 1.0),
    "Orange": (1.0, 0.487, 0.0, 1.0),
    "Silver": (1.0, 1.0, 1.0, 1.0),
    "Grey": (0.7, 0.7, 0.7, 1.0),
    "Blue": (0.0, 0.0, 0.8, 1.0),
}


class Shape(NamedTuple):
    """A primitive: ``("sphere", (r,))`` or ``("cylinder", (r, length))`` at ``xyz``/``rpy`` (m, rad)
    in the link frame."""

    kind: str
    size: Tuple[float, ...]
    xyz: Vec = (0.0, 0.0, 0.0)
    rpy: Vec = (0.0, 0.0, 0.0)


class Link(NamedTuple):
    """Mass (kg), centre of mass (m, link frame), principal inertias (kg m², about the COM), shapes."""

    name: str
    mass: float
    com: Vec
    inertia: Vec
    material: str
    collision: Sequence[Shape] = ()
    extra_visual: Sequence[Shape] = ()  # visual-only shapes (parts whose collision model is not shipped)


class Joint(NamedTuple):
    """A joint; angles in degrees, speeds in °/s, efforts in N m (revolute joints only)."""

    name: str
    parent: str
    child: str
    xyz: Vec
    rpy: Vec = (0.0, 0.0, 0.0)
    axis: Optional[Vec] = None  # None: fixed joint
    range_deg: float = 0.0  # symmetric: [-range, +range]
    speed_deg: float = 0.0
    effort: float = 0.0
    friction: float = 0.0


# Arm links: 2 kg each but the two light wrist bodies, as in the paper's description.
_ARM_INERTIA = (0.041 / 3.0, 0.003, 0.0356 / 3.0)  # kg m²
_SEGMENT_SPHERES_Y = 0.06  # lateral offset of the elbow spheres (m)

LINKS: List[Link] = [
    Link("lwr_arm_0_link", 2.0, (0.0, 0.0, 0.055), (0.0229 / 6.0, 0.0036, 0.0229 / 6.0), "Grey",
         [Shape("cylinder", (0.07, 0.11), (0.0, 0.0, 0.055))]),
    Link("lwr_arm_1_link", 2.0, (0.0, -0.06, 0.13), _ARM_INERTIA, "Blue",
         [Shape("sphere", (0.07,)), Shape("sphere", (0.07,), (0.0, -_SEGMENT_SPHERES_Y, 0.2)),
          Shape("cylinder", (0.07, 0.208), (0.0, -0.03, 0.1), (0.291, 0.0, 0.0))]),
    Link("lwr_arm_2_link", 2.0, (0.0, 0.06, 0.07), _ARM_INERTIA, "Blue",
         [Shape("sphere", (0.07,), (0.0, 0.0, 0.2)), Shape("sphere", (0.07,), (0.0, _SEGMENT_SPHERES_Y, 0.0)),
          Shape("cylinder", (0.07, 0.208), (0.0, 0.03, 0.1), (0.291, 0.0, 0.0))]),
    Link("lwr_arm_3_link", 2.0, (0.0, 0.06, 0.13), _ARM_INERTIA, "Blue",
         [Shape("sphere", (0.07,)), Shape("sphere", (0.07,), (0.0, _SEGMENT_SPHERES_Y, 0.2)),
          Shape("cylinder", (0.07, 0.208), (0.0, 0.03, 0.1), (-0.291, 0.0, 0.0))]),
    Link("lwr_arm_4_link", 2.0, (0.0, -0.06, 0.07), _ARM_INERTIA, "Blue",
         [Shape("sphere", (0.07,), (0.0, 0.0, 0.2)), Shape("sphere", (0.07,), (0.0, -_SEGMENT_SPHERES_Y, 0.0)),
          Shape("cylinder", (0.07, 0.208), (0.0, -0.03, 0.1), (-0.291, 0.0, 0.0))]),
    Link("lwr_arm_5_link", 2.0, (0.0, 0.0, 0.124), (0.0379520 / 3.0, 0.003, 0.0325520 / 3.0), "Blue",
         [Shape("sphere", (0.07,)), Shape("sphere", (0.07,), (0.0, -0.04, 0.19)),
          Shape("cylinder", (0.07, 0.198), (0.0, -0.02, 0.095), (0.207, 0.0, 0.0))]),
    Link("lwr_arm_6_link", 0.2, (0.0, 0.0, 0.0625), (0.0125 / 24.0,) * 3, "Grey",
         extra_visual=[Shape("cylinder", (0.06, 0.078), (0.0, 0.0, 0.039))]),
    Link("lwr_arm_7_link", 0.2, (0.0, 0.0, 0.0), (0.1 / 3.0,) * 3, "DarkGrey",
         [Shape("cylinder", (0.04, 0.046))],
         extra_visual=[Shape("cylinder", (0.033, 0.03), (0.0, 0.0, 0.016))]),
    Link("adaptor_kuka", 0.1, (0.0, 0.0, 0.0), (0.01, 0.01, 0.01), "Black",
         extra_visual=[Shape("cylinder", (0.04, 0.045), (0.0, 0.0, 0.0225))]),
    Link("force_torque_sensor", 0.5, (-0.000007, 0.001524, 0.027591), (0.1 / 3.0,) * 3, "Silver",
         [Shape("cylinder", (0.04, 0.0333), (0.0, 0.0, -0.0333))]),
    Link("end_effector", 1.0, (-0.000007, 0.001524, 0.027591), (0.00409836, 0.00061475, 0.00409836), "Black",
         extra_visual=[Shape("cylinder", (0.035, 0.015), (0.0, 0.0, 0.0075))]),
    Link("end_effector_sponge", 1.0, (-0.000007, 0.001524, 0.027591), (0.00409836, 0.00061475, 0.00409836),
         "Silver", extra_visual=[Shape("cylinder", (0.005, 0.25), (0.0, 0.0, -0.006))]),
    Link("end_effector_ball", 0.05, (0.0, 0.0, 0.0), (0.015, 0.015, 0.015), "Black",
         [Shape("sphere", (0.015,))]),
]

# Joint i of the arm is KUKA's axis A(i+1). The z joints turn ±170°, the y joints ±120°.
JOINTS: List[Joint] = [
    Joint("lwr_arm_0_joint", "lwr_arm_0_link", "lwr_arm_1_link", (0.0, 0.0, 0.11), (0.0, 0.0, PI), (0, 0, 1),
          170.0, 110.0, 204.0),
    Joint("lwr_arm_1_joint", "lwr_arm_1_link", "lwr_arm_2_link", (0.0, 0.0, 0.20), axis=(0, 1, 0),
          range_deg=120.0, speed_deg=110.0, effort=306.0, friction=10.0),
    Joint("lwr_arm_2_joint", "lwr_arm_2_link", "lwr_arm_3_link", (0.0, 0.0, 0.20), axis=(0, 0, 1),
          range_deg=170.0, speed_deg=130.0, effort=204.0),
    Joint("lwr_arm_3_joint", "lwr_arm_3_link", "lwr_arm_4_link", (0.0, 0.0, 0.20), axis=(0, -1, 0),
          range_deg=120.0, speed_deg=130.0, effort=306.0),
    Joint("lwr_arm_4_joint", "lwr_arm_4_link", "lwr_arm_5_link", (0.0, 0.0, 0.20), axis=(0, 0, 1),
          range_deg=170.0, speed_deg=130.0, effort=204.0),
    Joint("lwr_arm_5_joint", "lwr_arm_5_link", "lwr_arm_6_link", (0.0, 0.0, 0.19), axis=(0, 1, 0),
          range_deg=120.0, speed_deg=180.0, effort=306.0),
    Joint("lwr_arm_6_joint", "lwr_arm_6_link", "lwr_arm_7_link", (0.0, 0.0, 0.078), (0.0, 0.0, PI), (0, 0, 1),
          170.0, 180.0, 204.0),
    Joint("lwr_arm_7_joint", "lwr_arm_7_link", "adaptor_kuka", (0.0, 0.0, 0.032), (0.0, 0.0, PI)),
    Joint("force_torque_sensor_mount", "adaptor_kuka", "force_torque_sensor", (0.0, 0.0, 0.0453)),
    Joint("end_effector_joint", "force_torque_sensor", "end_effector", (0.0, 0.0, 0.02)),
    Joint("end_effector_joint_sponge", "end_effector", "end_effector_sponge", (0.0, 0.0, 0.015)),
    Joint("end_effector_ball", "end_effector_sponge", "end_effector_ball", (0.0, 0.0, 0.12)),
]

SOFT_MARGIN_DEG = 2.0  # ROS safety controller: soft limits this far inside the hard ones
SAFETY_GAIN = 30.0  # k_position and k_velocity of the safety controller
DAMPING = 1.0  # N m s/rad, every arm joint

# Contact parameters of the ball tip for PyBullet (pushing with the arm).
BALL_CONTACT = {"lateral_friction": 1.0, "rolling_friction": 1.0, "spinning_friction": 1.0,
                "contact_stiffness": 10.0, "contact_damping": 0.5}


def _num(v: float) -> str:
    """Shortest text that reads back as exactly ``v`` (repr), without a trailing ``.0``."""
    text = repr(float(v))
    if text == "-0.0":
        return "0"
    return text[:-2] if text.endswith(".0") else text


def _vec(v: Sequence[float]) -> str:
    return " ".join(_num(x) for x in v)


def _origin(xyz: Vec, rpy: Vec) -> str:
    return f'<origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>'


def _geometry(shape: Shape) -> str:
    if shape.kind == "sphere":
        return f'<sphere radius="{_num(shape.size[0])}"/>'
    if shape.kind == "cylinder":
        return f'<cylinder radius="{_num(shape.size[0])}" length="{_num(shape.size[1])}"/>'
    raise ValueError(f"unknown shape kind {shape.kind!r}")


def _link(link: Link) -> List[str]:
    ixx, iyy, izz = link.inertia
    out = [f'  <link name="{link.name}">',
           "    <inertial>",
           f"      {_origin(link.com, (0.0, 0.0, 0.0))}",
           f'      <mass value="{_num(link.mass)}"/>',
           f'      <inertia ixx="{_num(ixx)}" ixy="0" ixz="0" iyy="{_num(iyy)}" iyz="0" izz="{_num(izz)}"/>',
           "    </inertial>"]
    for shape in list(link.collision) + list(link.extra_visual):
        out += ["    <visual>", f"      {_origin(shape.xyz, shape.rpy)}",
                f"      <geometry>{_geometry(shape)}</geometry>",
                f'      <material name="{link.material}"/>', "    </visual>"]
    for shape in link.collision:
        out += ["    <collision>", f"      {_origin(shape.xyz, shape.rpy)}",
                f"      <geometry>{_geometry(shape)}</geometry>", "    </collision>"]
    if link.name == "end_effector_ball":
        out.append("    <contact>")
        out += [f'      <{k} value="{_num(v)}"/>' for k, v in BALL_CONTACT.items()]
        out.append("    </contact>")
    out.append("  </link>")
    return out


def _joint(joint: Joint) -> List[str]:
    kind = "fixed" if joint.axis is None else "revolute"
    out = [f'  <joint name="{joint.name}" type="{kind}">',
           f'    <parent link="{joint.parent}"/>',
           f'    <child link="{joint.child}"/>',
           f"    {_origin(joint.xyz, joint.rpy)}"]
    if joint.axis is not None:
        hard, soft = math.radians(joint.range_deg), math.radians(joint.range_deg - SOFT_MARGIN_DEG)
        out += [f'    <axis xyz="{_vec(joint.axis)}"/>',
                f'    <limit lower="{_num(-hard)}" upper="{_num(hard)}" '
                f'velocity="{_num(math.radians(joint.speed_deg))}" effort="{_num(joint.effort)}"/>',
                f'    <safety_controller soft_lower_limit="{_num(-soft)}" soft_upper_limit="{_num(soft)}" '
                f'k_position="{_num(SAFETY_GAIN)}" k_velocity="{_num(SAFETY_GAIN)}"/>',
                f'    <dynamics damping="{_num(DAMPING)}" friction="{_num(joint.friction)}"/>']
    out.append("  </joint>")
    return out


def _transmission(joint: Joint) -> List[str]:
    base = joint.name[: -len("_joint")]
    return [f'  <transmission name="{base}_transmission">',
            "    <type>transmission_interface/SimpleTransmission</type>",
            f'    <joint name="{joint.name}">',
            "      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>",
            "    </joint>",
            f'    <actuator name="{base}_motor">',
            "      <mechanicalReduction>1</mechanicalReduction>",
            "    </actuator>",
            "  </transmission>"]


def urdf_text() -> str:
    """The whole description, as written to :data:`OUT`."""
    lines = ['<?xml version="1.0"?>',
             "<!-- KUKA LWR 4 with the OpTaS paper's tool chain (ball tip), primitives only.",
             "     Generated by scripts/make_kuka_lwr_urdf.py from its parameter table: "
             "edit the table, not this file. -->",
             '<robot name="kuka_lwr">']
    for name, rgba in MATERIALS.items():
        lines += [f'  <material name="{name}">', f'    <color rgba="{_vec(rgba)}"/>', "  </material>"]
    joints_by_child = {j.child: j for j in JOINTS}
    for link in LINKS:  # each joint right after its child link's parent, so the file reads base to tip
        if link.name in joints_by_child:
            lines += _joint(joints_by_child[link.name])
        lines += _link(link)
    for joint in JOINTS:
        if joint.axis is not None:
            lines += _transmission(joint)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the shipped file instead of writing it")
    parser.add_argument("--out", type=Path, default=OUT, help=f"where to write (default: {OUT.name} in the package)")
    args = parser.parse_args(argv)
    text = urdf_text()
    if args.check:
        if not args.out.is_file() or args.out.read_text() != text:
            print(f"{args.out} differs from the table; run scripts/make_kuka_lwr_urdf.py", file=sys.stderr)
            return 1
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
