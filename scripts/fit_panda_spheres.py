"""Fit the Panda's body spheres to its collision geometry and write ``safetyfilter/constraints/panda_spheres.py``.

Run from the repository root (``PYTHONPATH=src python scripts/fit_panda_spheres.py``; ``--check`` compares with
the committed table instead of writing it). Deterministic: the same example-robot-data gives the same table.

Geometry: ``pinocchio.buildGeomFromUrdf(model, urdf, COLLISION)`` on the model of ``Manipulator.panda()`` (the
finger joints locked), which loads the URDF's collision STL meshes through coal (``BVHModel``: vertices and
triangles) and the fingers' collision boxes (``coal.Box``: their 8 corners). Each geometry object sits at
``placement`` in its parent joint's frame; its points are expressed in the frame of its link (the geometry's
``parentFrame``), except the fingers', which are rigid with the hand in the locked model and go to
``panda_hand`` (:data:`GROUP_OF`).

Points to cover, per link: every mesh vertex and box corner, and, on every triangle, the points of a
barycentric grid (:data:`FACE_GRID` steps per edge), so that the triangles between vertices are covered as
well as their corners (a box is convex: its corners covered by one sphere cover it).

Fit, per link: ``k`` clusters of the points (k-means, scipy, several deterministic starts), each covered by
the smallest ball found for its points (Badoiu-Clarkson iterations from the centroid, then the radius is the
largest distance of the cluster's points, so the cover is exact by construction, rounded *up* to 0.1 mm).
Budget: start with one sphere per link and split, one sphere at a time, the link whose extra sphere lowers
the total swept volume ``sum 4/3 pi r^3`` most, until :data:`TOTAL` spheres.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.cluster.vq import kmeans2

TOTAL = 24
"""The number of spheres in all."""
FACE_GRID = 4
"""Barycentric grid steps per triangle edge (points on each face, besides its vertices)."""
STARTS = 8
"""k-means starts per (link, k); the smallest total volume is kept."""
ROUND = 1e-4
"""Offsets are rounded to this (m); radii are then rounded up to it, after the cover is recomputed."""
GROUP_OF = {"panda_leftfinger": "panda_hand", "panda_rightfinger": "panda_hand"}
"""Links whose geometry is fitted on another frame (rigid with it in the locked model)."""
OUT = Path(__file__).resolve().parents[1] / "src" / "safetyfilter" / "constraints" / "panda_spheres.py"


def link_points(robot) -> dict[str, np.ndarray]:
    """Every point to cover, per target frame name, in that frame's coordinates."""
    import coal

    from safetyfilter.systems import panda

    urdf = panda.urdf_path()
    share = urdf.parents[4]  # .../share, where package://example-robot-data/... resolves
    model = robot.model
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(share)])
    out: dict[str, list[np.ndarray]] = {}
    for obj in geom.geometryObjects:
        g = obj.geometry
        if isinstance(g, coal.Box):
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
            local = corners * np.asarray(g.halfSide)
        else:
            local = mesh_points(g)
        local = local * np.asarray(obj.meshScale)
        in_joint = local @ obj.placement.rotation.T + obj.placement.translation
        name = GROUP_OF.get(model.frames[obj.parentFrame].name, model.frames[obj.parentFrame].name)
        frame = model.frames[model.getFrameId(name)]
        if frame.parentJoint != obj.parentJoint:
            raise RuntimeError(f"{obj.name}: its joint {obj.parentJoint} is not {name}'s {frame.parentJoint}")
        F = frame.placement  # the target frame in the joint's frame
        out.setdefault(name, []).append((in_joint - F.translation) @ F.rotation)
    return {k: np.vstack(v) for k, v in out.items()}


def mesh_points(g) -> np.ndarray:
    """A coal BVH's vertices and a barycentric grid on each of its triangles."""
    V = np.asarray(g.vertices(), dtype=float)
    tris = np.array([[g.tri_indices(i)[j] for j in range(3)] for i in range(g.num_tris)], dtype=int)
    n = FACE_GRID
    bary = np.array([(a, b, n - a - b) for a in range(n + 1) for b in range(n + 1 - a)], float) / n
    face = np.einsum("kj,tjd->tkd", bary, V[tris]).reshape(-1, 3)
    return np.vstack([V, face])


def ball(P: np.ndarray, iters: int = 2000) -> tuple[np.ndarray, float]:
    """A small ball containing every point of ``P`` (Badoiu-Clarkson, then the exact cover radius)."""
    c = P.mean(axis=0)
    for i in range(1, iters + 1):
        far = P[np.argmax(((P - c) ** 2).sum(axis=1))]
        c = c + (far - c) / (i + 1)
    c = np.round(c / ROUND) * ROUND
    r = float(np.sqrt(((P - c) ** 2).sum(axis=1)).max())
    return c, math.ceil(r / ROUND - 1e-9) * ROUND


def fit(P: np.ndarray, k: int) -> list[tuple[np.ndarray, float]]:
    """``k`` balls covering ``P``: the best (least total volume) of :data:`STARTS` k-means starts."""
    if k == 1:
        return [ball(P)]
    best, best_vol = None, np.inf
    for seed in range(STARTS):
        _, label = kmeans2(P, k, minit="++", seed=seed, iter=50)
        if len(np.unique(label)) < k:
            continue
        balls = [ball(P[label == j]) for j in range(k)]
        vol = sum(r ** 3 for _, r in balls)
        if vol < best_vol:
            best, best_vol = balls, vol
    return best if best is not None else [ball(P)]


def fit_all(points: dict[str, np.ndarray], total: int) -> dict[str, list[tuple[np.ndarray, float]]]:
    """Greedy split of the sphere budget over the links (see the module docstring)."""
    k = dict.fromkeys(points, 1)
    cur = {n: fit(P, 1) for n, P in points.items()}
    cand = {n: fit(P, 2) for n, P in points.items()}
    vol = lambda balls: sum(r ** 3 for _, r in balls)  # noqa: E731
    while sum(k.values()) < total:
        name = max(points, key=lambda n: vol(cur[n]) - vol(cand[n]))
        k[name] += 1
        cur[name] = cand[name]
        cand[name] = fit(points[name], k[name] + 1)
    return cur


def render(balls: dict[str, list[tuple[np.ndarray, float]]], points: dict[str, np.ndarray]) -> str:
    n = sum(len(b) for b in balls.values())
    npts = sum(len(P) for P in points.values())
    lines = [
        '"""The Franka Panda\'s body spheres: ``(frame, offset (m, in the frame), radius (m))``.',
        "",
        "GENERATED by scripts/fit_panda_spheres.py from example-robot-data's panda.urdf collision geometry (the",
        "STL meshes of panda_link0..7 and the hand, loaded through pinocchio.buildGeomFromUrdf and coal, and the",
        "fingers' collision boxes, which are rigid with the hand in Manipulator.panda()'s locked model). Every",
        f"mesh vertex, box corner and point of a {FACE_GRID}-step barycentric grid on every triangle ({npts} points)",
        f"lies inside a sphere on its own link. {n} spheres. Do not edit by hand: run the script again.",
        '"""',
        "",
        "SPHERES = (",
    ]
    for name, bs in balls.items():
        for c, r in bs:
            off = ", ".join(f"{x:.4f}" for x in c)
            lines.append(f'    ("{name}", ({off}), {r:.4f}),')
    lines.append(")")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the committed table, do not write")
    args = parser.parse_args(argv)
    import safetyfilter as sf

    robot = sf.Manipulator.panda()
    points = link_points(robot)
    balls = fit_all(points, TOTAL)
    text = render(balls, points)
    for name, bs in balls.items():
        P = points[name]
        d = np.min([np.linalg.norm(P - c, axis=1) - r for c, r in bs], axis=0)
        print(f"{name:16s} {len(bs)} spheres, {len(P):5d} points, radii "
              f"{', '.join(f'{r:.4f}' for _, r in bs)}; worst point {d.max() * 1e3:+.2f} mm (<= 0: inside)")
    total_volume = sum(4 / 3 * math.pi * r ** 3 for bs in balls.values() for _, r in bs)
    print(f"{sum(len(b) for b in balls.values())} spheres, total volume {total_volume * 1e3:.2f} litres")
    if args.check:
        same = OUT.read_text() == text
        print("the committed table is up to date" if same else f"{OUT} differs from a fresh fit")
        return 0 if same else 1
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
