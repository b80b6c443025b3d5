"""How far a body's geometry reaches along a direction: the support function of Drake's
shapes (a mesh's convex hull), over the bodies of a link, in the world frame. The planar
arm's link 2 is measured with it when a file gives no tip frame."""

from __future__ import annotations

import math

import numpy as np
from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, Mesh, Role, Sphere

__all__ = ["geometry_support", "shape_support", "unit"]


def unit(v):
    return np.asarray(v, float) / np.linalg.norm(v)


def shape_support(shape, d) -> float:
    """max over the shape's points p of p . d, in the shape's own frame (d a unit vector);
    None for a shape without a finite extent."""
    d = np.asarray(d, float)
    if isinstance(shape, Box):
        return float(np.abs(d) @ (np.array([shape.width(), shape.depth(), shape.height()]) / 2))
    if isinstance(shape, Cylinder):
        return abs(d[2]) * shape.length() / 2 + shape.radius() * math.hypot(d[0], d[1])
    if isinstance(shape, Capsule):
        return abs(d[2]) * shape.length() / 2 + shape.radius()
    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, Ellipsoid):
        return float(np.linalg.norm(np.array([shape.a(), shape.b(), shape.c()]) * d))
    if isinstance(shape, (Mesh, Convex)):
        hull = shape.GetConvexHull()
        return max(float(hull.vertex(k) @ d) for k in range(hull.num_vertices()))
    return None


def geometry_support(plant, scene_graph, context, bodies, d_W, roles=None) -> tuple:
    """(max over the geometry of `bodies` of p_W . d_W, the role used, the geometry names):
    the first of `roles` with any geometry of finite extent; (None, None, ()) if none."""
    inspector = scene_graph.model_inspector()
    for role in roles or (Role.kIllustration, Role.kProximity):
        best, names = None, []
        for body in bodies:
            X_WB = body.EvalPoseInWorld(context)
            frame_id = plant.GetBodyFrameIdIfExists(body.index())
            if frame_id is None:
                continue
            for gid in inspector.GetGeometries(frame_id, role):
                X_WG = X_WB @ inspector.GetPoseInFrame(gid)
                local = shape_support(inspector.GetShape(gid), X_WG.rotation().inverse() @ d_W)
                if local is None:
                    continue
                value = float(X_WG.translation() @ d_W) + local
                best = value if best is None else max(best, value)
                names.append(inspector.GetName(gid))
        if best is not None:
            return best, role, tuple(names)
    return None, None, ()
