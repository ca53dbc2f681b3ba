"""See robots and plans: a VTK view (on screen, or off screen to PNG) and a browser view.

Importing this package is light (NumPy only); VTK, trimesh and viser are imported when
first used. Install them with ``pip install 'optas[viz]'``.

**One call for an example's ``--view`` option** — render a plan to a PNG and, if asked,
serve it in the browser::

    import optas.visualize as viz
    viz.show_plan(robot, Q, t, obstacles=[([0.5, 0, 0.4], 0.1)], png="plan.png", browser=args.view)

**The VTK view** (the published ``optas.Visualizer`` API)::

    vis = optas.Visualizer(camera_position=[2, 2, 1.5])
    vis.grid_floor()
    vis.robot(robot, q, display_link_names=True)
    vis.robot_traj(robot, Q, alpha_spec={"style": "A"})
    vis.save("view.png")   # off screen when there is no display; returns at once
    vis.start()            # interactive window where there is a display

**The browser view** (interactive, animated, served on 127.0.0.1 only; the page loads
nothing from the internet)::

    viz.save_plan("plan.npz", robot, Q, t, obstacles=..., paths={"target": P})
    viz.serve(robot, plan="plan.npz", port=8080)     # or: optas view robot.urdf --plan plan.npz

**Collision geometry**: give :mod:`optas.collision` obstacles (boxes, capsules, spheres, planes,
point clouds; with numbers) as ``obstacles`` and a :class:`~optas.collision.RobotGeometry` as
``geometry`` to draw the robot's fitted balls too; both views draw them, and plan files keep them::

    geometry = optas.collision.robot_geometry(robot)
    viz.show_plan(robot, Q, t, obstacles=[Box("table", ...), Points("scan", P, 0.01)], geometry=geometry)
    viz.clearance_plot(geometry, Q, t, obstacles=..., margin=0.01, png="clearance.png")

Plan files (``.npz``/``.json``: ``joint_names``, ``t``, ``Q`` ndof×N, ``obstacles`` K×4,
``paths``, ``shapes``, ``balls``) are described in :mod:`optas.visualize.plan`. Robot visuals (every URDF
geometry, ``package://`` paths, material colours) come from
:mod:`optas.visualize.urdf_visuals`; a missing mesh file is a :class:`MeshNotFoundWarning`.
"""

from __future__ import annotations

from .plan import Plan, load_plan, make_plan, save_plan  # noqa: F401  (NumPy only)
from .urdf_visuals import DEFAULT_RGBA, MeshNotFoundWarning  # noqa: F401  (NumPy only at import)

# Heavy names, resolved on first use so that ``import optas.visualize`` does not load VTK.
_LAZY = {
    "Visualizer": ("vtk_view", "Visualizer"),
    "has_display": ("vtk_view", "has_display"),
    "serve": ("browser", "serve"),
    "ViewServer": ("browser", "ViewServer"),
    "show_plan": ("show", "show_plan"),
    "render_plan": ("show", "render_plan"),
    "cli_view": ("cli", "cli_view"),
    "add_view_arguments": ("cli", "add_view_arguments"),
    "clearance_plot": ("clearance", "clearance_plot"),
    "clearance_curves": ("clearance", "clearance_curves"),
}

__all__ = ["Plan", "load_plan", "make_plan", "save_plan", "MeshNotFoundWarning", "DEFAULT_RGBA", *_LAZY]


def __getattr__(name: str):
    import importlib

    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(f".{module}", __name__), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'optas.visualize' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
