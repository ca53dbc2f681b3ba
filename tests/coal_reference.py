"""Exact distances from coal (Pinocchio's collision models of the same URDF): the judge of optas.collision.

Pinocchio (numeric only) builds the URDF's collision ``GeometryModel``: meshes as coal BVH models
(distances to their triangles), primitives exactly. Joint vectors are mapped from optas's ordering
through :class:`robot_paths.PinocchioReference`. A test dependency, never a run-time one.
"""

from __future__ import annotations

from typing import Dict, List

import numpy as np

from robot_paths import PinocchioReference, example_robot_data_dir


class CoalScene:
    """The collision geometry of one robot, posed at optas joint vectors."""

    def __init__(self, urdf_path: str, actuated_joint_names):
        import coal
        import pinocchio as pin

        self.coal, self.pin = coal, pin
        self.ref = PinocchioReference(urdf_path, actuated_joint_names)
        share = str(example_robot_data_dir().parent.parent)
        self.model, self.cmodel, _ = pin.buildModelsFromUrdf(urdf_path, package_dirs=[share], mimic=True,
                                                            geometry_types=[pin.GeometryType.COLLISION,
                                                                            pin.GeometryType.VISUAL])
        self.data, self.cdata = self.model.createData(), self.cmodel.createData()
        self.by_link: Dict[str, List[int]] = {}
        for i, g in enumerate(self.cmodel.geometryObjects):
            self.by_link.setdefault(self.model.frames[g.parentFrame].name, []).append(i)

    def pose(self, q) -> None:
        """Place every geometry at the optas joint vector ``q``."""
        self.pin.updateGeometryPlacements(self.model, self.data, self.cmodel, self.cdata, self.ref.q(q))

    def _placement(self, i: int):
        M = self.cdata.oMg[i]
        return self.coal.Transform3s(M.rotation, M.translation)

    def link_distance(self, link: str, shape, transform) -> float:
        """Exact distance (m) between ``link``'s geometry and a coal shape at a ``coal.Transform3s``."""
        best = np.inf
        for i in self.by_link[link]:
            res = self.coal.DistanceResult()
            d = self.coal.distance(self.cmodel.geometryObjects[i].geometry, self._placement(i), shape, transform,
                                   self.coal.DistanceRequest(), res)
            best = min(best, d)
        return float(best)

    def pair_distance(self, a: str, b: str) -> float:
        """Exact distance (m) between two links' geometry."""
        best = np.inf
        for i in self.by_link[a]:
            for j in self.by_link[b]:
                res = self.coal.DistanceResult()
                d = self.coal.distance(self.cmodel.geometryObjects[i].geometry, self._placement(i),
                                       self.cmodel.geometryObjects[j].geometry, self._placement(j),
                                       self.coal.DistanceRequest(), res)
                best = min(best, d)
        return float(best)

    def link_point(self, link: str) -> np.ndarray:
        """A point on the link's surface (world frame, m): a vertex of its first mesh, or its frame's origin."""
        i = self.by_link[link][0]
        g = self.cmodel.geometryObjects[i].geometry
        M = self.cdata.oMg[i]
        if hasattr(g, "vertices"):
            V = np.asarray(g.vertices())
            return M.rotation @ V[len(V) // 2] + M.translation
        return np.asarray(M.translation)


def transform(position, rotation=None):
    """A ``coal.Transform3s`` (rotation identity by default)."""
    import coal

    return coal.Transform3s(np.eye(3) if rotation is None else np.asarray(rotation, float), np.asarray(position, float))
