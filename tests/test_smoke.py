import subprocess
import sys


def test_import_is_light():
    code = ("import sys, optas; "
            "print(sorted(m for m in ('vtk', 'pybullet', 'matplotlib', 'rospy', 'pyvista') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_version_and_casadi_names():
    import casadi

    import optas

    assert isinstance(optas.__version__, str)
    for name in ("SX", "DM", "MX", "Function", "vertcat", "horzcat", "vec", "sumsqr", "sqrt", "diag"):
        assert getattr(optas, name) is getattr(casadi, name)
    assert optas.det is not casadi.det  # same values, smaller SX graphs (tests/test_linalg.py)
    assert optas.np.pi == optas.pi
