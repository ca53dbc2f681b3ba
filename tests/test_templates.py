"""optas.templates.Manager without ROS: life cycle, config, timing, and the ROS classes' light import."""

import subprocess
import sys

import numpy as np
import pytest

import optas
from optas.templates import Manager, load_config


class PointIK(Manager):
    """Move a 2-D point towards a goal given as a parameter (a real QP, solved by CasADi)."""

    def setup_solver(self):
        point = optas.TaskModel("point", 2, time_derivs=[0])
        builder = optas.OptimizationBuilder(T=1, tasks=[point])
        y = builder.get_model_state("point", 0)
        goal = builder.add_parameter("goal", 2)
        w = float(self.config.get("weight", 1.0))
        builder.add_cost_term("goal", w * optas.sumsqr(y - goal))
        builder.add_bound_inequality_constraint("box", -1.0, y, 1.0)
        return optas.CasADiSolver(builder.build()).setup("qrqp", {"print_iter": False, "print_header": False,
                                                                 "print_info": False})

    def is_ready(self):
        return True

    def reset(self, goal):
        self.solver.reset_parameters({"goal": goal})

    def get_target(self):
        return self.solution["point/y"]


def test_manager_life_cycle(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("weight: 2.0\nname: demo\n")
    m = PointIK(str(cfg), record_solver_perf=True)
    assert m.config == {"weight": 2.0, "name": "demo"}
    assert m.is_first_solve() and m.num_solves == 0 and m.solution is None and m.get_solver_duration() is None
    m.reset([0.5, 3.0])
    m.solve()
    assert not m.is_first_solve() and m.num_solves == 1 and m.did_solve()
    assert np.allclose(m.get_target().full().flatten(), [0.5, 1.0], atol=1e-6)  # clipped by the box
    assert m.get_solver_duration() > 0
    m.reset_manager()
    assert m.num_solves == 0 and m.solution is None and m.is_first_solve()


def test_manager_without_config_and_without_timing():
    m = PointIK()
    assert m.config == {}
    m.reset([0.1, 0.2])
    m.solve()
    assert m.get_solver_duration() is None and m.num_solves == 1


def test_setup_solver_must_return_the_solver():
    class Forgetful(PointIK):
        def setup_solver(self):
            super().setup_solver()

    with pytest.raises(TypeError, match="must return"):
        Forgetful()


def test_abstract_methods_are_required():
    class Incomplete(Manager):
        def setup_solver(self):
            return object()

    with pytest.raises(TypeError):
        Incomplete()


def test_config_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        load_config(str(tmp_path / "nope.yaml"))
    bad = tmp_path / "list.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="mapping"):
        load_config(str(bad))
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_config(str(empty)) == {}
    assert load_config(None) == {}


def test_templates_import_without_ros():
    code = ("import sys, optas.templates as t; print(t.ROSController.__name__, "
            "sorted(m for m in ('rospy', 'pybullet', 'std_msgs', 'sensor_msgs') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "ROSController []"


def test_nonfinite_fields_walks_messages():
    from optas.templates import _nonfinite_fields

    class Inner:
        __slots__ = ["x"]
        _slot_types = ["float64"]

        def __init__(self, x):
            self.x = x

    class Msg:
        __slots__ = ["name", "position", "inner", "items"]
        _slot_types = ["string[]", "float64[]", "pkg/Inner", "pkg/Inner[]"]

        def __init__(self, position, inner, items):
            self.name, self.position, self.inner, self.items = ["a"], position, inner, items

    assert _nonfinite_fields(Msg([1.0], Inner(0.0), [Inner(1.0)])) == []
    assert _nonfinite_fields(Msg([float("nan")], Inner(float("inf")), [Inner(1.0), Inner(float("nan"))])) == \
        ["position", "inner.x", "items[1].x"]
