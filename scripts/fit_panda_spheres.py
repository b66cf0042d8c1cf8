"""Fit the Panda's body spheres to its collision geometry and write ``safetyfilter/constraints/panda_spheres.py``.

Run from the repository root (``PYTHONPATH=src python scripts/fit_panda_spheres.py``; ``--check`` compares with
the committed table instead of writing it). Deterministic: the same example-robot-data gives the same table.

Geometry: ``pinocchio.buildGeomFromUrdf(model, urdf, COLLISION)`` on the model of ``Manipulator.panda()`` (the
finger joints locked), which loads the URDF's collision STL meshes through coal (``BVHModel``: vertices and
triangles) and the fingers' collision boxes (``coal.Box``: their 8 corners). Each geometry object sits at
``placement`` in its parent joint's frame; its points are expressed in the frame of its link (the geometry's
``parentFrame``), except the fingers', which are rigid with the hand in the locked model and go to
``panda_hand`` (:data:`GROUP_OF`).

Surface to cover, per link: every triangle of its meshes and of its boxes' faces (a box as 12 triangles), each
cut into congruent sub-triangles by an ``n``-step barycentric grid, ``n`` the least with every sub-triangle edge
``<= SUB_EDGE``. The fit assigns every *sub-triangle* to one sphere that contains its three corners; a ball is
convex, so it then contains the whole sub-triangle, and the spheres cover every point of every face exactly (no
bulge between samples; the only slack is the radii's rounding up). ``--check`` also verifies this assignment and
measures the worst excess of the points of a :data:`VERIFY_GRID`-step grid on every original triangle.

Fit, per link: ``k`` clusters of the sub-triangles (k-means, scipy, several deterministic starts, on the
corners and the :data:`FACE_GRID`-step grid points of the original triangles, then every sub-triangle to the
centre nearest its centroid), each covered by the smallest ball
found for its sub-triangles' corners (Badoiu-Clarkson iterations from the centroid on their convex hull, then
the radius is the largest distance of the corners, so the cover is exact by construction, rounded *up* to
0.1 mm). Budget: start with one sphere per link and add, one sphere at a time, the link's extra sphere that
lowers the total swept volume ``sum 4/3 pi r^3`` most (a fresh fit with one more sphere, or one of its spheres
split in two, whichever is smaller), until :data:`TOTAL` spheres.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.cluster.vq import kmeans2, vq

TOTAL = 24
"""The number of spheres in all."""
SUB_EDGE = 0.004
"""Longest edge of a sub-triangle (m): each is covered whole by one sphere."""
FACE_GRID = 4
"""Barycentric grid steps per triangle edge of :func:`link_points` (the points a test or probe may check)."""
VERIFY_GRID = 32
"""Barycentric grid steps per triangle edge of the independent coverage measurement."""
STARTS = 8
"""k-means starts per (link, k); the smallest total volume is kept."""
ROUND = 1e-4
"""Offsets are rounded to this (m); radii are then rounded up to it, after the cover is recomputed."""
GROUP_OF = {"panda_leftfinger": "panda_hand", "panda_rightfinger": "panda_hand"}
"""Links whose geometry is fitted on another frame (rigid with it in the locked model)."""
OUT = Path(__file__).resolve().parents[1] / "src" / "safetyfilter" / "constraints" / "panda_spheres.py"


def link_triangles(robot) -> dict[str, np.ndarray]:
    """Every collision triangle, (m, 3, 3), per target frame name, in that frame's coordinates."""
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
            local = box_triangles(np.asarray(g.halfSide))
        else:
            V = np.asarray(g.vertices(), dtype=float)
            tris = np.array([[g.tri_indices(i)[j] for j in range(3)] for i in range(g.num_tris)], dtype=int)
            local = V[tris]
        local = local * np.asarray(obj.meshScale)
        in_joint = local @ obj.placement.rotation.T + obj.placement.translation
        name = GROUP_OF.get(model.frames[obj.parentFrame].name, model.frames[obj.parentFrame].name)
        frame = model.frames[model.getFrameId(name)]
        if frame.parentJoint != obj.parentJoint:
            raise RuntimeError(f"{obj.name}: its joint {obj.parentJoint} is not {name}'s {frame.parentJoint}")
        F = frame.placement  # the target frame in the joint's frame
        out.setdefault(name, []).append((in_joint - F.translation) @ F.rotation)
    return {k: np.concatenate(v) for k, v in out.items()}


def box_triangles(half: np.ndarray) -> np.ndarray:
    """A box's 6 faces as 12 triangles (12, 3, 3), centred at the origin."""
    out = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for s in (-1.0, 1.0):
            quad = np.zeros((4, 3))
            quad[:, axis] = s
            quad[:, u] = [-1, 1, 1, -1]
            quad[:, v] = [-1, -1, 1, 1]
            out += [quad[[0, 1, 2]], quad[[0, 2, 3]]]
    return np.array(out) * half


def grid_points(T: np.ndarray, n: int) -> np.ndarray:
    """The points of an ``n``-step barycentric grid on every triangle of ``T`` (m, 3, 3), corners included."""
    bary = np.array([(a, b, n - a - b) for a in range(n + 1) for b in range(n + 1 - a)], float) / n
    return np.einsum("kj,tjd->tkd", bary, T).reshape(-1, 3)


def link_points(robot) -> dict[str, np.ndarray]:
    """Every corner and the points of a :data:`FACE_GRID`-step grid on every triangle, per target frame."""
    return {k: grid_points(T, FACE_GRID) for k, T in link_triangles(robot).items()}


def subdivide(T: np.ndarray, edge: float) -> np.ndarray:
    """Every triangle of ``T`` cut into ``n**2`` congruent sub-triangles, edges ``<= edge`` (M, 3, 3)."""
    longest = np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2).max(axis=1)
    steps = np.maximum(1, np.ceil(longest / edge - 1e-9)).astype(int)
    out = []
    for n in np.unique(steps):
        up = [((a, b), (a + 1, b), (a, b + 1)) for a in range(n) for b in range(n - a)]
        down = [((a + 1, b), (a, b + 1), (a + 1, b + 1)) for a in range(n - 1) for b in range(n - 1 - a)]
        corners = np.array([[(a, b, n - a - b) for a, b in tri] for tri in up + down], float) / n  # (s, 3, 3)
        out.append(np.einsum("skj,tjd->tskd", corners, T[steps == n]).reshape(-1, 3, 3))
    return np.concatenate(out)


def ball(P: np.ndarray, iters: int = 2000) -> tuple[np.ndarray, float]:
    """A small ball containing every point of ``P`` (Badoiu-Clarkson on its hull, then the exact cover radius)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        H = P[ConvexHull(P).vertices]  # the farthest point from any centre is a hull vertex
    except QhullError:  # flat or tiny: all points
        H = P
    c = H.mean(axis=0)
    for i in range(1, iters + 1):
        far = H[np.argmax(((H - c) ** 2).sum(axis=1))]
        c = c + (far - c) / (i + 1)
    c = np.round(c / ROUND) * ROUND
    r = float(np.sqrt(((P - c) ** 2).sum(axis=1)).max())
    return c, math.ceil(r / ROUND - 1e-9) * ROUND


def fit(S: np.ndarray, k: int, P: np.ndarray) -> tuple[list[tuple[np.ndarray, float]], np.ndarray]:
    """``k`` balls, each containing the corners of its sub-triangles of ``S`` (M, 3, 3), and each sub-triangle's
    ball: the best (least total volume) of :data:`STARTS` k-means starts on the points ``P``, every sub-triangle
    to the centre nearest its centroid."""
    if k == 1:
        return [ball(S.reshape(-1, 3))], np.zeros(len(S), int)
    C = S.mean(axis=1)
    best, best_vol = None, np.inf
    for seed in range(STARTS):
        centres, _ = kmeans2(P, k, minit="++", seed=seed, iter=50)
        label, _ = vq(C, centres)
        if len(np.unique(label)) < k:
            continue
        balls = [ball(S[label == j].reshape(-1, 3)) for j in range(k)]
        vol = sum(r ** 3 for _, r in balls)
        if vol < best_vol:
            best, best_vol = (balls, label), vol
    return best if best is not None else fit(S, 1, P)


def grow(S: np.ndarray, P: np.ndarray, balls, label) -> tuple[list[tuple[np.ndarray, float]], np.ndarray]:
    """One ball more: the better of a fresh fit and the split of the current ball whose split saves most."""
    best = fit(S, len(balls) + 1, P)
    vol = lambda bs: sum(r ** 3 for _, r in bs)  # noqa: E731
    for j in range(len(balls)):
        mine = np.flatnonzero(label == j)
        if len(mine) < 2:
            continue
        sub = S[mine].mean(axis=1)
        halves, sl = fit(S[mine], 2, sub[np.linspace(0, len(sub) - 1, min(4000, len(sub))).astype(int)])
        if len(halves) < 2:
            continue
        new = label.copy()
        new[mine[sl == 1]] = len(balls)
        cand = [*balls[:j], halves[0], *balls[j + 1:], halves[1]]
        if vol(cand) < vol(best[0]):
            best = (cand, new)
    return best


def fit_all(tris: dict[str, np.ndarray], points: dict[str, np.ndarray],
            total: int) -> dict[str, list[tuple[np.ndarray, float]]]:
    """Greedy split of the sphere budget over the links (see the module docstring)."""
    cur = {n: fit(S, 1, points[n]) for n, S in tris.items()}
    cand = {n: grow(S, points[n], *cur[n]) for n, S in tris.items()}
    vol = lambda balls: sum(r ** 3 for _, r in balls)  # noqa: E731
    while sum(len(c[0]) for c in cur.values()) < total:
        name = max(tris, key=lambda n: vol(cur[n][0]) - vol(cand[n][0]))
        cur[name] = cand[name]
        cand[name] = grow(tris[name], points[name], *cur[name])
    return {n: c[0] for n, c in cur.items()}


def uncovered(S: np.ndarray, balls) -> int:
    """How many sub-triangles of ``S`` have no ball containing all three corners (0: the faces are covered)."""
    inside = np.zeros(len(S), bool)
    for c, r in balls:
        inside |= (np.linalg.norm(S - c, axis=2) <= r).all(axis=1)
    return int((~inside).sum())


def excess(P: np.ndarray, balls) -> float:
    """The largest distance (m) of a point of ``P`` outside every ball (<= 0: all inside)."""
    return float(np.min([np.linalg.norm(P - c, axis=1) - r for c, r in balls], axis=0).max())


def finger_offsets(robot) -> dict[str, np.ndarray]:
    """Where the locked model puts each finger frame of :data:`GROUP_OF`, in its target frame (m)."""
    model = robot.model
    out = {}
    for name, target in GROUP_OF.items():
        T = model.frames[model.getFrameId(target)].placement.inverse() * model.frames[model.getFrameId(name)].placement
        out[name] = np.asarray(T.translation)
    return out


def render(balls: dict[str, list[tuple[np.ndarray, float]]], tris: dict[str, np.ndarray], nsub: int,
           fingers: dict[str, np.ndarray]) -> str:
    from safetyfilter.systems.panda import LOCKED_JOINTS

    n = sum(len(b) for b in balls.values())
    ntri = sum(len(T) for T in tris.values())
    locked = ", ".join(f"{k} = {v:g}" for k, v in LOCKED_JOINTS.items())
    lines = [
        '"""The Franka Panda\'s body spheres: ``(frame, offset (m, in the frame), radius (m))``.',
        "",
        "GENERATED by scripts/fit_panda_spheres.py from example-robot-data's panda.urdf collision geometry (the",
        "STL meshes of panda_link0..7 and the hand, loaded through pinocchio.buildGeomFromUrdf and coal, and the",
        "fingers' collision boxes, which are rigid with the hand in Manipulator.panda()'s locked model,",
        f"{locked}). Every point of every face ({ntri} triangles,",
        f"cut into {nsub} sub-triangles with edges <= {SUB_EDGE * 1e3:g} mm, each with its three corners inside one",
        "sphere, which being convex contains it) lies inside a sphere on its own link.",
        f"{n} spheres. Do not edit by hand: run the script again.",
        '"""',
        "",
        "SPHERES = (",
    ]
    for name, bs in balls.items():
        for c, r in bs:
            off = ", ".join(f"{x:.4f}" for x in c)
            lines.append(f'    ("{name}", ({off}), {r:.4f}),')
    lines.append(")")
    lines += ["", "FINGER_OFFSETS = {"]
    for name, t in fingers.items():
        lines.append(f'    "{name}": ({", ".join(f"{x:.6f}" for x in t)}),')
    lines += ["}", '"""Each finger frame\'s position (m) in panda_hand\'s frame with the fingers locked as fitted."""']
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the committed table, do not write")
    args = parser.parse_args(argv)
    import safetyfilter as sf

    robot = sf.Manipulator.panda()
    tris = link_triangles(robot)
    subs = {k: subdivide(T, SUB_EDGE) for k, T in tris.items()}
    balls = fit_all(subs, link_points(robot), TOTAL)
    text = render(balls, tris, sum(len(S) for S in subs.values()), finger_offsets(robot))
    bad = 0
    for name, bs in balls.items():
        miss = uncovered(subs[name], bs)
        bad += miss
        worst = excess(grid_points(tris[name], VERIFY_GRID), bs)
        print(f"{name:16s} {len(bs)} spheres, {len(subs[name]):6d} sub-triangles ({miss} not in one sphere), radii "
              f"{', '.join(f'{r * 1e3:.1f}' for _, r in bs)} mm; {VERIFY_GRID}-step grid worst {worst * 1e3:+.3f} mm")
    total_volume = sum(4 / 3 * math.pi * r ** 3 for bs in balls.values() for _, r in bs)
    print(f"{sum(len(b) for b in balls.values())} spheres, total volume {total_volume * 1e3:.2f} litres")
    if bad:
        print(f"{bad} sub-triangles are not inside one sphere")
        return 1
    if args.check:
        same = OUT.read_text() == text
        print("the committed table is up to date" if same else f"{OUT} differs from a fresh fit")
        return 0 if same else 1
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
