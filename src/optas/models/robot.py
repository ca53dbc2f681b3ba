"""Robot models loaded from URDF (file, string or xacro) with symbolic kinematics.

Joint vectors ``q`` are ``ndof``×1 in the order of :attr:`RobotModel.actuated_joint_names`
(URDF joint order, mimic joints excluded). Positions are in metres, angles in
radians. "Global" quantities are expressed in the frame of the root link; a
``base_link`` argument expresses them in that link's frame instead.
"""

from __future__ import annotations

import pathlib
import warnings
from typing import TYPE_CHECKING, Dict, List, Optional, Sequence, Tuple, cast

import casadi as cs
import numpy as np

from ..exceptions import ShapeError, UnknownNameError, closest_names, unknown_name
from ..linalg import det
from ..spatialmath import ArrayType, CasADiArrayType
from .kinematic_tree import KinematicTree, build_tree
from .kinematics import TreeKinematics, quat_conj, quat_mul
from .model import Model
from .urdf_loading import load_urdf

if TYPE_CHECKING:
    from .dynamics import RigidBodyDynamics

_AXES = {"x": 0, "y": 1, "z": 2}

# Output kinds whose value is a column vector (flattened under numpy_output).
_VECTOR_KINDS = {"position", "quaternion", "rpy", "axis"}


class RobotModel(Model):
    """A robot from a URDF description, with kinematics and dynamics as CasADi expressions.

    Args:
        urdf_filename: path of a URDF file.
        urdf_string: URDF XML as a string.
        xacro_filename: path of a xacro file (needs the ``xacro`` package).
        name: model name (defaults to the URDF robot name); prefixes variable labels.
        time_derivs: time-derivative orders to optimise (0 position, 1 velocity, ...).
        qddlim: acceleration limit (rad/s² or m/s²), a scalar or one per actuated joint.
        T: optional number of time steps.
        param_joints: joints that enter a problem as parameters, not decision variables.
        floating_base: add a 6-DoF floating base (x, y, z, roll, pitch, yaw) above the root.
    """

    def __init__(
        self,
        urdf_filename: Optional[str] = None,
        urdf_string: Optional[str] = None,
        xacro_filename: Optional[str] = None,
        name: Optional[str] = None,
        time_derivs: Sequence[int] = (0,),
        qddlim: Optional[ArrayType] = None,
        T: Optional[int] = None,
        param_joints: Sequence[str] = (),
        floating_base: bool = False,
    ):
        self._urdf, self._source, self._urdf_dirname = load_urdf(urdf_filename, urdf_string, xacro_filename)
        if floating_base:
            _add_floating_base(self._urdf)
        self._param_joints_requested = list(param_joints or [])
        self._qddlim = qddlim
        self._rebuild()
        for j in self._param_joints_requested:
            if j not in self.actuated_joint_names:
                if j in self._tree.joints:
                    raise ValueError(
                        f"param_joints entry {j!r} is a {self._tree.joints[j].type} joint"
                        f"{' (mimic)' if self._tree.joints[j].mimic else ''}, not an actuated joint"
                    )
                raise UnknownNameError(
                    f"param_joints entry {j!r} is not a joint of robot {self._urdf.name!r}; closest actuated "
                    f"joints: {closest_names(j, self.actuated_joint_names)}"
                )
        super().__init__(name or self._urdf.name, self.ndof, time_derivs, "q", self._make_dlim(), T)

    # ------------------------------------------------------------------ structure

    def _rebuild(self) -> None:
        """(Re)derive the tree, names and caches after the URDF changed."""
        self._tree: KinematicTree = build_tree(self._urdf, self._source)
        self._actuated = [j.name for j in self._tree.joints.values() if j.is_actuated]
        self._kinematics: Optional[TreeKinematics] = None
        self._functions: Dict[tuple, cs.Function] = {}
        self._dynamics: Optional[RigidBodyDynamics] = None

    def _make_dlim(self) -> Dict[int, Sequence]:
        dlim: Dict[int, Sequence] = {
            0: (self.lower_optimized_joint_limits, self.upper_optimized_joint_limits),
            1: (-self.velocity_optimized_joint_limits, self.velocity_optimized_joint_limits),
        }
        if self._qddlim is not None:
            a = cs.DM(np.asarray(self._qddlim, dtype=float))
            if a.numel() == 1:
                a = cs.DM.ones(self.ndof) * float(a)
            if a.numel() != self.ndof:
                raise ShapeError(f"qddlim must be a scalar or have ndof={self.ndof} entries, got {a.numel()}")
            a = self.extract_optimized_dimensions(cs.vec(a))
            dlim[2] = (-a, a)
        return dlim

    def get_limits(self, time_deriv: int):
        """``(lower, upper)`` limits of the optimised joints (``num_opt_joints``×1) for order ``time_deriv``."""
        if time_deriv not in self.dlim:
            raise ValueError(
                f"robot {self.name!r} has no limits for time derivative {time_deriv}; "
                f"known orders: {sorted(self.dlim)} (acceleration limits need qddlim=...)"
            )
        return self.dlim[time_deriv]

    def get_urdf(self):
        """The ``urdf_parser_py.urdf.Robot`` (including frames added in code)."""
        return self._urdf

    def get_urdf_dirname(self) -> Optional[pathlib.Path]:
        """Directory of the URDF/xacro file (absolute, a ``pathlib.Path`` as published), or ``None`` for a string."""
        return None if self._urdf_dirname is None else pathlib.Path(self._urdf_dirname)

    @property
    def joint_names(self) -> List[str]:
        """Every joint in URDF order."""
        return list(self._tree.joints)

    @property
    def link_names(self) -> List[str]:
        """Every link in URDF order."""
        return [link.name for link in self._urdf.links]

    @property
    def actuated_joint_names(self) -> List[str]:
        """Names of the degrees of freedom, the ordering of ``q``."""
        return list(self._actuated)

    @property
    def ndof(self) -> int:
        """Number of degrees of freedom (length of ``q``)."""
        return len(self._actuated)

    @property
    def parameter_joint_names(self) -> List[str]:
        """Actuated joints held as parameters, in the order of ``q``."""
        return [j for j in self._actuated if j in self._param_joints_requested]

    @property
    def parameter_joint_indexes(self) -> List[int]:
        """Indexes into ``q`` of the parameter joints."""
        return [i for i, j in enumerate(self._actuated) if j in self._param_joints_requested]

    @property
    def optimized_joint_names(self) -> List[str]:
        """Actuated joints that are decision variables, in the order of ``q``."""
        return [j for j in self._actuated if j not in self._param_joints_requested]

    @property
    def optimized_joint_indexes(self) -> List[int]:
        """Indexes into ``q`` of the optimised joints."""
        return [i for i, j in enumerate(self._actuated) if j not in self._param_joints_requested]

    @property
    def num_opt_joints(self) -> int:
        """Number of optimised joints."""
        return len(self.optimized_joint_indexes)

    @property
    def num_param_joints(self) -> int:
        """Number of parameter joints."""
        return len(self.parameter_joint_indexes)

    def extract_optimized_dimensions(self, values: ArrayType) -> CasADiArrayType:
        """Rows of ``values`` (``ndof``×n) belonging to the optimised joints."""
        values = self._as_joint_array(values, "values")
        return values[self.optimized_joint_indexes, :]

    def extract_parameter_dimensions(self, values: ArrayType) -> CasADiArrayType:
        """Rows of ``values`` (``ndof``×n) belonging to the parameter joints."""
        values = self._as_joint_array(values, "values")
        return values[self.parameter_joint_indexes, :]

    def get_actuated_joint_index(self, joint_name: str) -> int:
        """Index of ``joint_name`` in ``q``."""
        if joint_name not in self._actuated:
            raise unknown_name("actuated joint", joint_name, self._actuated)
        return self._actuated.index(joint_name)

    def get_root_link(self) -> str:
        """Name of the root link (the global frame)."""
        return self._tree.root

    def _urdf_joint(self, joint):
        name = joint if isinstance(joint, str) else joint.name
        for j in self._urdf.joints:
            if j.name == name:
                return j
        raise unknown_name("joint", name, self.joint_names)

    def get_joint_origin(self, joint) -> Tuple[cs.DM, cs.DM]:
        """``(xyz, rpy)`` of a joint's origin in its parent link frame (name or URDF joint)."""
        j = self._urdf_joint(joint)
        if j.origin is None:
            return cs.DM.zeros(3), cs.DM.zeros(3)
        return cs.DM(j.origin.xyz or [0, 0, 0]), cs.DM(j.origin.rpy or [0, 0, 0])

    def get_joint_axis(self, joint) -> cs.DM:
        """Unit axis (3×1) of a joint in its joint frame (name or URDF joint)."""
        j = self._urdf_joint(joint)
        return cs.DM(self._tree.joints[j.name].axis)

    def get_link_visual_origin(self, link) -> Tuple[cs.DM, cs.DM]:
        """``(xyz, rpy)`` of a link's first visual in the link frame (name or URDF link)."""
        name = link if isinstance(link, str) else link.name
        self._tree.check_link(name)
        ul = self._urdf.link_map[name]
        visual = ul.visual if getattr(ul, "visual", None) is not None else None
        if visual is None or visual.origin is None:
            return cs.DM.zeros(3), cs.DM.zeros(3)
        return cs.DM(visual.origin.xyz or [0, 0, 0]), cs.DM(visual.origin.rpy or [0, 0, 0])

    # --------------------------------------------------------------------- limits

    def _joint_vector(self, attr: str, names: List[str]) -> cs.DM:
        return cs.DM([getattr(self._tree.joints[j], attr) for j in names]) if names else cs.DM(0, 1)

    @property
    def lower_actuated_joint_limits(self) -> cs.DM:
        """Lower position limits of the actuated joints (``-inf`` for continuous joints)."""
        return self._joint_vector("lower", self._actuated)

    @property
    def upper_actuated_joint_limits(self) -> cs.DM:
        """Upper position limits of the actuated joints (``inf`` for continuous joints)."""
        return self._joint_vector("upper", self._actuated)

    @property
    def velocity_actuated_joint_limits(self) -> cs.DM:
        """Velocity limits of the actuated joints (``inf`` where the URDF gives none)."""
        return self._joint_vector("velocity", self._actuated)

    @property
    def lower_optimized_joint_limits(self) -> cs.DM:
        """Lower position limits of the optimised joints."""
        return self._joint_vector("lower", self.optimized_joint_names)

    @property
    def upper_optimized_joint_limits(self) -> cs.DM:
        """Upper position limits of the optimised joints."""
        return self._joint_vector("upper", self.optimized_joint_names)

    @property
    def velocity_optimized_joint_limits(self) -> cs.DM:
        """Velocity limits of the optimised joints."""
        return self._joint_vector("velocity", self.optimized_joint_names)

    @property
    def effort_actuated_joint_limits(self) -> cs.DM:
        """Effort limits (N m or N) of the actuated joints."""
        return self._joint_vector("effort", self._actuated)

    def get_joint_lower_limit(self, joint) -> float:
        """Lower position limit of a joint (name or URDF joint)."""
        return self._tree.joints[self._urdf_joint(joint).name].lower

    def get_joint_upper_limit(self, joint) -> float:
        """Upper position limit of a joint (name or URDF joint)."""
        return self._tree.joints[self._urdf_joint(joint).name].upper

    def get_velocity_joint_limit(self, joint) -> float:
        """Velocity limit of a joint (name or URDF joint)."""
        return self._tree.joints[self._urdf_joint(joint).name].velocity

    # ------------------------------------------------------------ editing the tree

    def add_base_frame(self, base_link: str, xyz: Optional[ArrayType] = None,
                       rpy: Optional[ArrayType] = None, joint_name: Optional[str] = None) -> None:
        """Add a new root link ``base_link``; the old root sits at ``xyz``/``rpy`` in it."""
        from urdf_parser_py.urdf import Joint as UJoint, Link as ULink, Pose

        if base_link in self.link_names:
            raise ValueError(f"add_base_frame: link {base_link!r} already exists in robot {self.name!r}")
        joint_name = joint_name or f"{base_link}_and_{self._tree.root}_joint"
        self._check_new_joint_name(joint_name)
        old_root = self._tree.root
        self._urdf.add_link(ULink(name=base_link))
        self._urdf.add_joint(UJoint(name=joint_name, parent=base_link, child=old_root, joint_type="fixed",
                                    origin=Pose(xyz=_list3(xyz), rpy=_list3(rpy))))
        self._rebuild()

    def add_fixed_link(self, link: str, parent_link: str, xyz: Optional[ArrayType] = None,
                       rpy: Optional[ArrayType] = None, joint_name: Optional[str] = None) -> None:
        """Attach a new link (a tool tip, a camera) rigidly to ``parent_link`` at ``xyz``/``rpy``."""
        from urdf_parser_py.urdf import Joint as UJoint, Link as ULink, Pose

        self._tree.check_link(parent_link)
        if link in self.link_names:
            raise ValueError(f"add_fixed_link: link {link!r} already exists in robot {self.name!r}")
        joint_name = joint_name or f"{parent_link}_and_{link}_joint"
        self._check_new_joint_name(joint_name)
        self._urdf.add_link(ULink(name=link))
        self._urdf.add_joint(UJoint(name=joint_name, parent=parent_link, child=link, joint_type="fixed",
                                    origin=Pose(xyz=_list3(xyz), rpy=_list3(rpy))))
        self._rebuild()

    def _check_new_joint_name(self, joint_name: str) -> None:
        if joint_name in self.joint_names:
            raise ValueError(f"joint {joint_name!r} already exists in robot {self.name!r}")

    # ------------------------------------------------------------ random sampling

    def get_random_joint_positions(self, n: int = 1, xlim=None, ylim=None, zlim=None,
                                   base_link: Optional[str] = None, max_tries: int = 10000) -> cs.DM:
        """``ndof``×n random joint positions within the limits.

        Continuous joints sample in [-π, π]. With ``xlim``/``ylim``/``zlim``
        (``(lo, hi)`` metres in ``base_link``'s frame, root by default), only
        samples that put every link inside that box are kept.
        """
        lo = np.array(self.lower_actuated_joint_limits.full()).flatten()
        hi = np.array(self.upper_actuated_joint_limits.full()).flatten()
        lo = np.where(np.isfinite(lo), lo, -np.pi)
        hi = np.where(np.isfinite(hi), hi, np.pi)
        limits = [(i, lim) for i, lim in enumerate((xlim, ylim, zlim)) if lim is not None]
        if not limits:
            return cs.DM(np.random.uniform(lo[:, None], hi[:, None], size=(self.ndof, n)))
        base = base_link or self.get_root_link()
        self._tree.check_link(base)
        positions = cs.Function(
            "all_link_positions", [self._kin().q],
            [cs.horzcat(*(self._relative_position(link, base) for link in self.link_names))],
        )
        out = []
        for _ in range(max_tries):
            q = np.random.uniform(lo, hi)
            P = positions(q).full()
            if all(np.all((P[i] >= lim[0]) & (P[i] <= lim[1])) for i, lim in limits):
                out.append(q)
                if len(out) == n:
                    return cs.DM(np.array(out).T)
        raise RuntimeError(
            f"get_random_joint_positions: found {len(out)} of {n} samples inside the box "
            f"x={xlim}, y={ylim}, z={zlim} (frame {base!r}) after {max_tries} tries; is the box reachable?"
        )

    def get_random_pose_in_global_link(self, link_name: str) -> cs.DM:
        """World transform (4×4) of the link ``link_name`` at random joint positions."""
        return self.get_global_link_transform(link_name, self.get_random_joint_positions())

    # ----------------------------------------------------------------- kinematics

    def _kin(self) -> TreeKinematics:
        if self._kinematics is None:
            self._kinematics = TreeKinematics(self._tree, self._actuated)
        return self._kinematics

    def _relative_position(self, link: str, base: Optional[str]) -> cs.SX:
        k = self._kin()
        if base is None or base == self._tree.root:
            return k.position[link]
        return k.rotation[base].T @ (k.position[link] - k.position[base])

    def _expression(self, kind: str, link: str, base: Optional[str], extra=None) -> cs.SX:
        """SX expression (of the symbol ``q``) of a kinematic quantity."""
        self._tree.check_link(link)
        if base is not None:
            self._tree.check_link(base)
            if base == self._tree.root:
                base = None
        k = self._kin()
        if kind == "transform":
            R = self._expression("rotation", link, base)
            p = self._expression("position", link, base)
            return cs.vertcat(cs.horzcat(R, p), cs.DM([[0.0, 0.0, 0.0, 1.0]]))
        if kind == "position":
            return self._relative_position(link, base)
        if kind == "rotation":
            R = k.rotation[link]
            return R if base is None else k.rotation[base].T @ R
        if kind == "quaternion":
            ql = k.quaternion[link]
            return ql if base is None else quat_mul(quat_conj(k.quaternion[base]), ql)
        if kind == "rpy":
            R = self._expression("rotation", link, base)
            return cs.vertcat(
                cs.atan2(R[2, 1], R[2, 2]),
                cs.atan2(-R[2, 0], cs.sqrt(R[2, 1] ** 2 + R[2, 2] ** 2)),
                cs.atan2(R[1, 0], R[0, 0]),
            )
        if kind == "axis":
            R = self._expression("rotation", link, base)
            if isinstance(extra, str):
                if extra not in _AXES:
                    raise ValueError(f"axis must be 'x', 'y', 'z' or a 3-vector in the link frame, got {extra!r}")
                return R[:, _AXES[extra]]
            # A direction given in the link frame (normalised), as a hashable tuple (see _axis_key).
            a = np.asarray(extra, dtype=float)
            return R @ cs.DM(a / np.linalg.norm(a))
        if kind == "geometric_jacobian":
            J = k.geometric_jacobian(link)
            if base is None:
                return J
            Jb = k.geometric_jacobian(base)
            Rbt = k.rotation[base].T
            d = k.position[link] - k.position[base]
            lin = Rbt @ (J[:3, :] - Jb[:3, :] + cs.skew(d) @ Jb[3:, :])
            ang = Rbt @ (J[3:, :] - Jb[3:, :])
            return cs.vertcat(lin, ang)
        if kind == "linear_jacobian":
            return self._expression("geometric_jacobian", link, base)[:3, :]
        if kind == "angular_geometric_jacobian":
            return self._expression("geometric_jacobian", link, base)[3:, :]
        if kind == "angular_analytical_jacobian":
            return cs.jacobian(self._expression("rpy", link, base), k.q)
        if kind == "analytical_jacobian":
            return cs.vertcat(self._expression("linear_jacobian", link, base),
                              self._expression("angular_analytical_jacobian", link, base))
        raise ValueError(f"unknown kinematic quantity {kind!r}")

    def _function(self, kind: str, link: str, base: Optional[str] = None, extra=None) -> cs.Function:
        if kind == "axis":
            extra = _axis_key(extra)
        key = (kind, link, base, extra)
        f = self._functions.get(key)
        if f is None:
            expr = self._expression(kind, link, base, extra)
            label = f"{kind}_{link}" + (f"_in_{base}" if base else "")
            f = cs.Function(_safe(label), [self._kin().q], [expr], ["q"], [kind])
            self._functions[key] = f
        return f

    def _as_joint_array(self, q, what: str = "q"):
        if isinstance(q, (cs.SX, cs.MX, cs.DM)):
            arr = q
        else:
            a = np.asarray(q, dtype=float)
            if a.ndim == 0:
                a = a.reshape(1)
            arr = cs.DM(a)
        if arr.shape[0] != self.ndof:
            if arr.shape[0] == 1 and arr.shape[1] == self.ndof:
                return arr.T
            raise ShapeError(
                f"{what}: robot {self.name!r} expects {self.ndof} rows (one per actuated joint: "
                f"{', '.join(self._actuated)}), got shape {arr.shape}"
            )
        return arr

    def _evaluate(self, kind: str, link: str, q, base: Optional[str] = None, extra=None):
        """Evaluate at ``q``; for several columns, vectors are stacked side by side and matrices
        (transforms, rotations, Jacobians) come as a list, one per column (the published contract)."""
        f = self._function(kind, link, base, extra)
        q = self._as_joint_array(q)
        n = q.shape[1]
        if n == 1:
            return f(q)
        if kind in _VECTOR_KINDS:
            return f.map(n)(q)
        return [f(q[:, i]) for i in range(n)]

    def _public_function(self, kind: str, link: str, base: Optional[str], extra, n: int,
                         numpy_output: bool):
        f = self._function(kind, link, base, extra)
        if n > 1:
            # Vectors: one mapped Function (columns side by side); matrices: a list per column.
            f = f.map(n) if kind in _VECTOR_KINDS else PerColumnFunction(f, n)
        if not numpy_output:
            return f
        flatten = kind in _VECTOR_KINDS and n == 1

        def numpy_function(q):
            out = f(self._as_joint_array(q))
            if isinstance(out, list):
                return [np.asarray(o.full()) for o in out]
            out = np.asarray(out.full())
            return out.flatten() if flatten else out

        return numpy_function

    def get_global_link_transform(self, link: str, q: ArrayType) -> CasADiArrayType:
        """World transform (4×4) of ``link``."""
        return self._evaluate("transform", link, q)

    def get_global_link_transform_function(self, link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q → `` world transform (4×4) of ``link``."""
        return self._public_function("transform", link, None, None, n, numpy_output)

    def get_link_transform(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """Transform (4×4) of ``link`` in ``base_link``'s frame: ``inv(T_base) @ T_link``."""
        return self._evaluate("transform", link, q, base_link)

    def get_link_transform_function(self, link: str, base_link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` transform of ``link`` in ``base_link``'s frame."""
        return self._public_function("transform", link, base_link, None, n, numpy_output)

    def get_global_link_position(self, link: str, q: ArrayType) -> CasADiArrayType:
        """World position (3×1, metres) of ``link``'s origin."""
        return self._evaluate("position", link, q)

    def get_global_link_position_function(self, link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` world position (3×1) of ``link``."""
        return self._public_function("position", link, None, None, n, numpy_output)

    def get_link_position(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """Position (3×1, metres) of ``link`` in ``base_link``'s frame."""
        return self._evaluate("position", link, q, base_link)

    def get_link_position_function(self, link: str, base_link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` position of ``link`` in ``base_link``'s frame."""
        return self._public_function("position", link, base_link, None, n, numpy_output)

    def get_global_link_rotation(self, link: str, q: ArrayType) -> CasADiArrayType:
        """World rotation matrix (3×3) of ``link``."""
        return self._evaluate("rotation", link, q)

    def get_global_link_rotation_function(self, link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` world rotation (3×3) of ``link``."""
        return self._public_function("rotation", link, None, None, n, numpy_output)

    def get_link_rotation(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """Rotation (3×3) of ``link`` in ``base_link``'s frame."""
        return self._evaluate("rotation", link, q, base_link)

    def get_link_rotation_function(self, link: str, base_link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` rotation of ``link`` in ``base_link``'s frame."""
        return self._public_function("rotation", link, base_link, None, n, numpy_output)

    def get_global_link_quaternion(self, link: str, q: ArrayType) -> CasADiArrayType:
        """World orientation of ``link`` as a unit quaternion (4×1, xyzw)."""
        return self._evaluate("quaternion", link, q)

    def get_global_link_quaternion_function(self, link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` world quaternion (4×1, xyzw) of ``link``."""
        return self._public_function("quaternion", link, None, None, n, numpy_output)

    def get_link_quaternion(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """Orientation quaternion (4×1, xyzw) of ``link`` in ``base_link``'s frame."""
        return self._evaluate("quaternion", link, q, base_link)

    def get_link_quaternion_function(self, link: str, base_link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` quaternion of ``link`` in ``base_link``'s frame."""
        return self._public_function("quaternion", link, base_link, None, n, numpy_output)

    def get_global_link_rpy(self, link: str, q: ArrayType) -> CasADiArrayType:
        """World roll, pitch, yaw (3×1, radians, URDF convention) of ``link``."""
        return self._evaluate("rpy", link, q)

    def get_global_link_rpy_function(self, link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` world roll, pitch, yaw of ``link``."""
        return self._public_function("rpy", link, None, None, n, numpy_output)

    def get_link_rpy(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """Roll, pitch, yaw (3×1, radians) of ``link`` in ``base_link``'s frame."""
        return self._evaluate("rpy", link, q, base_link)

    def get_link_rpy_function(self, link: str, base_link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` roll, pitch, yaw of ``link`` in ``base_link``'s frame."""
        return self._public_function("rpy", link, base_link, None, n, numpy_output)

    def get_global_link_axis(self, link: str, q: ArrayType, axis: str) -> CasADiArrayType:
        """World direction (3×1 unit vector) of ``link``'s ``axis`` ('x', 'y' or 'z')."""
        return self._evaluate("axis", link, q, None, axis)

    def get_global_link_axis_function(self, link: str, axis: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` world direction of ``link``'s ``axis``."""
        return self._public_function("axis", link, None, axis, n, numpy_output)

    def get_link_axis(self, link: str, q: ArrayType, axis: str, base_link: str) -> CasADiArrayType:
        """Direction (3×1) of ``link``'s ``axis`` in ``base_link``'s frame."""
        return self._evaluate("axis", link, q, base_link, axis)

    def get_link_axis_function(self, link: str, axis: str, base_link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` direction of ``link``'s ``axis`` in ``base_link``'s frame."""
        return self._public_function("axis", link, base_link, axis, n, numpy_output)

    def get_global_link_geometric_jacobian(self, link: str, q: ArrayType) -> CasADiArrayType:
        """Geometric Jacobian (6×ndof; rows linear then angular velocity, world frame) of ``link``."""
        return self._evaluate("geometric_jacobian", link, q)

    def get_global_link_geometric_jacobian_function(self, link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` world geometric Jacobian (6×ndof) of ``link``."""
        return self._public_function("geometric_jacobian", link, None, None, n, numpy_output)

    def get_link_geometric_jacobian(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """Geometric Jacobian (6×ndof) of ``link`` relative to ``base_link``, in ``base_link``'s frame.

        Its linear rows are the exact derivative of :meth:`get_link_position`,
        also when ``base_link`` moves with ``q``.
        """
        return self._evaluate("geometric_jacobian", link, q, base_link)

    def get_link_geometric_jacobian_function(self, link: str, base_link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` geometric Jacobian of ``link`` in ``base_link``'s frame."""
        return self._public_function("geometric_jacobian", link, base_link, None, n, numpy_output)

    def get_global_link_analytical_jacobian(self, link: str, q: ArrayType) -> CasADiArrayType:
        """Analytical Jacobian (6×ndof): linear rows, then d(rpy)/dq, world frame."""
        return self._evaluate("analytical_jacobian", link, q)

    def get_global_link_analytical_jacobian_function(self, link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` world analytical Jacobian (6×ndof) of ``link``."""
        return self._public_function("analytical_jacobian", link, None, None, n, numpy_output)

    def get_link_analytical_jacobian(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """Analytical Jacobian (6×ndof) of ``link`` in ``base_link``'s frame."""
        return self._evaluate("analytical_jacobian", link, q, base_link)

    def get_link_analytical_jacobian_function(self, link: str, base_link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` analytical Jacobian of ``link`` in ``base_link``'s frame."""
        return self._public_function("analytical_jacobian", link, base_link, None, n, numpy_output)

    def get_global_link_linear_jacobian(self, link: str, q: ArrayType) -> CasADiArrayType:
        """Linear-velocity Jacobian (3×ndof, world frame) of ``link``."""
        return self._evaluate("linear_jacobian", link, q)

    def get_global_link_linear_jacobian_function(self, link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` world linear Jacobian (3×ndof) of ``link``."""
        return self._public_function("linear_jacobian", link, None, None, n, numpy_output)

    def get_link_linear_jacobian(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """Linear Jacobian (3×ndof) of ``link`` in ``base_link``'s frame."""
        return self._evaluate("linear_jacobian", link, q, base_link)

    def get_link_linear_jacobian_function(self, link: str, base_link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` linear Jacobian of ``link`` in ``base_link``'s frame."""
        return self._public_function("linear_jacobian", link, base_link, None, n, numpy_output)

    def get_global_link_angular_geometric_jacobian(self, link: str, q: ArrayType) -> CasADiArrayType:
        """Angular-velocity Jacobian (3×ndof, world frame) of ``link``."""
        return self._evaluate("angular_geometric_jacobian", link, q)

    def get_global_link_angular_geometric_jacobian_function(self, link: str, n: int = 1, numpy_output: bool = False):
        """Function ``q →`` world angular geometric Jacobian (3×ndof) of ``link``."""
        return self._public_function("angular_geometric_jacobian", link, None, None, n, numpy_output)

    def get_link_angular_geometric_jacobian(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """Angular-velocity Jacobian (3×ndof) of ``link`` in ``base_link``'s frame."""
        return self._evaluate("angular_geometric_jacobian", link, q, base_link)

    def get_link_angular_geometric_jacobian_function(self, link: str, base_link: str, n: int = 1,
                                                     numpy_output: bool = False):
        """Function ``q →`` angular geometric Jacobian of ``link`` in ``base_link``'s frame."""
        return self._public_function("angular_geometric_jacobian", link, base_link, None, n, numpy_output)

    def get_global_link_angular_analytical_jacobian(self, link: str, q: ArrayType) -> CasADiArrayType:
        """d(rpy)/dq (3×ndof) of ``link``, world frame."""
        return self._evaluate("angular_analytical_jacobian", link, q)

    def get_global_link_angular_analytical_jacobian_function(self, link: str, n: int = 1,
                                                             numpy_output: bool = False):
        """Function ``q →`` d(rpy)/dq (3×ndof) of ``link``, world frame."""
        return self._public_function("angular_analytical_jacobian", link, None, None, n, numpy_output)

    def get_link_angular_analytical_jacobian(self, link: str, q: ArrayType, base_link: str) -> CasADiArrayType:
        """d(rpy)/dq (3×ndof) of ``link`` in ``base_link``'s frame."""
        return self._evaluate("angular_analytical_jacobian", link, q, base_link)

    def get_link_angular_analytical_jacobian_function(self, link: str, base_link: str, n: int = 1,
                                                      numpy_output: bool = False):
        """Function ``q →`` d(rpy)/dq of ``link`` in ``base_link``'s frame."""
        return self._public_function("angular_analytical_jacobian", link, base_link, None, n, numpy_output)

    def get_global_link_manipulability(self, link: str, q: ArrayType) -> CasADiArrayType:
        """Yoshikawa manipulability ``sqrt(det(J Jᵀ))`` (≥ 0) of ``link``'s geometric Jacobian in the
        world frame (rows: linear velocity in m/s, angular in rad/s, per unit joint rate).

        ``det(J Jᵀ)`` is clamped at 0: at a singular configuration (or for a link with fewer
        than six joints before it) round-off can make it slightly negative, and a NaN would
        end the solve.
        """
        J = self.get_global_link_geometric_jacobian(link, q)
        return cs.sqrt(cs.fmax(det(J @ J.T), 0.0))

    # ------------------------------------------------------------------- dynamics

    def _dyn(self):
        if self._dynamics is None:
            from .dynamics import RigidBodyDynamics

            self._dynamics = RigidBodyDynamics(self._tree, self._actuated)
        return self._dynamics

    def rnea(self, q: ArrayType, qd: ArrayType, qdd: ArrayType, gravity: Optional[ArrayType] = None):
        """Inverse dynamics: joint torques/forces (ndof×1, N m or N) for ``q``, ``qd``, ``qdd``.

        Gravity acts along −z of the root frame (9.81 m/s²) unless ``gravity``
        (a 3-vector in the root frame, m/s²) is given.
        """
        return self._dyn().rnea(self._as_joint_array(q, "q"), self._as_joint_array(qd, "qd"),
                                self._as_joint_array(qdd, "qdd"), gravity)

    def mass_matrix(self, q: ArrayType):
        """Joint-space mass matrix M(q) (ndof×ndof)."""
        return self._dyn().mass_matrix(self._as_joint_array(q, "q"))

    def gravity_torques(self, q: ArrayType, gravity: Optional[ArrayType] = None):
        """Torques that hold the robot still against gravity, g(q) (ndof×1)."""
        return self._dyn().gravity_torques(self._as_joint_array(q, "q"), gravity)

    def coriolis_centrifugal_torques(self, q: ArrayType, qd: ArrayType):
        """Coriolis and centrifugal torques C(q, qd) qd (ndof×1)."""
        return self._dyn().coriolis_centrifugal_torques(self._as_joint_array(q, "q"), self._as_joint_array(qd, "qd"))

    def forward_dynamics(self, q: ArrayType, qd: ArrayType, tau: ArrayType, gravity: Optional[ArrayType] = None):
        """Joint accelerations (ndof×1) produced by torques ``tau``: M⁻¹ (τ − C qd − g)."""
        return self._dyn().forward_dynamics(self._as_joint_array(q, "q"), self._as_joint_array(qd, "qd"),
                                            self._as_joint_array(tau, "tau"), gravity)


class PerColumnFunction:
    """``Q (ndof×n) →`` a list of n matrices, the wrapped ``casadi.Function`` applied per column.

    What a ``*_function(link, n=n)`` of a matrix quantity (transform, rotation,
    Jacobian) returns for ``n > 1``; ``function`` is the single-column Function.
    """

    def __init__(self, function: cs.Function, n: int):
        self.function = function
        self.n = int(n)

    def __call__(self, Q) -> list:
        Q = Q if isinstance(Q, (cs.DM, cs.SX, cs.MX)) else cs.DM(np.asarray(Q, dtype=float))
        if Q.shape[1] != self.n:
            raise ShapeError(f"{self.function.name()}: expected {self.n} columns (n={self.n}), got shape {Q.shape}")
        return [self.function(Q[:, i]) for i in range(self.n)]

    def size_in(self, i: int):
        """Shape of input ``i`` of the single-column Function."""
        return self.function.size_in(i)

    def size_out(self, i: int):
        """Shape of output ``i`` (one column's matrix)."""
        return self.function.size_out(i)

    def size1_in(self, i: int) -> int:
        """Rows of input ``i``."""
        return cast(int, self.function.size1_in(i))

    def size1_out(self, i: int) -> int:
        """Rows of output ``i``."""
        return cast(int, self.function.size1_out(i))

    def size2_in(self, i: int) -> int:
        """Columns of input ``i``."""
        return cast(int, self.function.size2_in(i))

    def size2_out(self, i: int) -> int:
        """Columns of output ``i``."""
        return cast(int, self.function.size2_out(i))


def _axis_key(axis):
    """``'x'``/``'y'``/``'z'``, or a 3-vector as a hashable tuple of floats."""
    if isinstance(axis, str):
        return axis
    a = np.asarray(cs.DM(axis).full() if isinstance(axis, cs.DM) else axis, dtype=float).ravel()
    if a.size != 3 or not np.all(np.isfinite(a)) or not np.linalg.norm(a) > 0:
        raise ValueError(f"axis must be 'x', 'y', 'z' or a non-zero 3-vector in the link frame, got {axis!r}")
    return tuple(float(v) for v in a)


def _deprecated(old: str, new: str):
    """A method ``old`` that warns and forwards to ``new`` (names of the published package's older releases)."""

    def method(self, *args, **kwargs):
        warnings.warn(f"RobotModel.{old} is deprecated; use RobotModel.{new}", DeprecationWarning, stacklevel=2)
        return getattr(self, new)(*args, **kwargs)

    method.__name__ = old
    method.__doc__ = f"Deprecated name of :meth:`{new}`."
    return method


_DEPRECATED_NAMES = {
    "get_global_geometric_jacobian": "get_global_link_geometric_jacobian",
    "get_global_analytical_jacobian": "get_global_link_analytical_jacobian",
    "get_geometric_jacobian": "get_link_geometric_jacobian",
    "get_analytical_jacobian": "get_link_analytical_jacobian",
    "get_global_linear_jacobian": "get_global_link_linear_jacobian",
    "get_linear_jacobian": "get_link_linear_jacobian",
    "get_global_angular_geometric_jacobian": "get_global_link_angular_geometric_jacobian",
    "get_global_angular_analytical_jacobian": "get_global_link_angular_analytical_jacobian",
    "get_angular_geometric_jacobian": "get_link_angular_geometric_jacobian",
    "get_angular_analytical_jacobian": "get_link_angular_analytical_jacobian",
}
for _old, _new in _DEPRECATED_NAMES.items():
    setattr(RobotModel, _old, _deprecated(_old, _new))
    setattr(RobotModel, f"{_old}_function", _deprecated(f"{_old}_function", f"{_new}_function"))


def _list3(v) -> List[float]:
    if v is None:
        return [0.0, 0.0, 0.0]
    a = np.asarray(cs.DM(v).full() if isinstance(v, cs.DM) else v, dtype=float).flatten()
    if a.size != 3:
        raise ShapeError(f"expected 3 values, got {a.size}")
    return cast(List[float], a.tolist())


def _safe(label: str) -> str:
    return "".join(c if c.isalnum() or c == "_" else "_" for c in label)


def _add_floating_base(urdf) -> None:
    """Insert x, y, z prismatic and yaw, pitch, roll revolute joints above the root link.

    The base pose is then ``transl(x, y, z) @ Rz(yaw) Ry(pitch) Rx(roll)`` (URDF rpy), and the
    dynamics treats these six joints like any other; like every Euler-angle chart it is
    singular (the mass matrix loses rank) at pitch = ±π/2.
    """
    from urdf_parser_py.urdf import Joint as UJoint, JointLimit, Link as ULink, Pose

    root = urdf.get_root()
    chain = [("x", "prismatic", [1, 0, 0]), ("y", "prismatic", [0, 1, 0]), ("z", "prismatic", [0, 0, 1]),
             ("yaw", "continuous", [0, 0, 1]), ("pitch", "continuous", [0, 1, 0]), ("roll", "continuous", [1, 0, 0])]
    parent = "floating_base_world"
    urdf.add_link(ULink(name=parent))
    for i, (label, jtype, axis) in enumerate(chain):
        child = root if i == len(chain) - 1 else f"floating_base_{label}_link"
        if child != root:
            urdf.add_link(ULink(name=child))
        limit = (JointLimit(lower=-np.inf, upper=np.inf, effort=np.inf, velocity=np.inf) if jtype == "prismatic"
                 else None)
        urdf.add_joint(UJoint(name=f"floating_base_{label}", parent=parent, child=child, joint_type=jtype,
                              axis=axis, origin=Pose(xyz=[0, 0, 0], rpy=[0, 0, 0]), limit=limit))
        parent = child
    # Floating joints must come first so that q starts with the base pose.
    urdf.joints = urdf.joints[-len(chain):] + urdf.joints[:-len(chain)]
