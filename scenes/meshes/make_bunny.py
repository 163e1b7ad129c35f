#!/usr/bin/env python3
"""Write scenes/meshes/bunny.obj: a closed, outward-wound, bunny-shaped surface.

Not the Stanford bunny (whose scan this repository does not ship): a smooth union of
ellipsoids (body, head, ears, tail, feet), facing +x, about 2 units long and 2 tall, its
lowest point at y = -1, meshed by marching tetrahedra on a grid (every cube cut into the same
six tetrahedra, so neighbouring cubes share their faces and the surface is watertight).
Standard library only: `python3 scenes/meshes/make_bunny.py`.
"""

import math
import os

# (centre, radii, tilt about z in degrees) of each ellipsoid.
PARTS = [
    ((-0.15, -0.35, 0.0), (0.80, 0.62, 0.58), 0.0),  # body
    ((0.55, 0.22, 0.0), (0.40, 0.36, 0.34), 0.0),  # head
    ((0.42, 0.78, 0.16), (0.13, 0.42, 0.11), 15.0),  # ears, leaning back
    ((0.42, 0.78, -0.16), (0.13, 0.42, 0.11), 15.0),
    ((-0.95, -0.30, 0.0), (0.20, 0.20, 0.20), 0.0),  # tail
    ((0.45, -0.85, 0.25), (0.30, 0.15, 0.14), 0.0),  # front feet
    ((0.45, -0.85, -0.25), (0.30, 0.15, 0.14), 0.0),
]
BLEND = 0.12  # smoothing length of the union
GRID = 30  # cubes along each axis
LO, HI = -1.3, 1.3


def ellipsoid(p, centre, radii, tilt):
    """An approximate signed distance to a tilted ellipsoid: (|q / r| - 1) min r."""
    c, s = math.cos(math.radians(tilt)), math.sin(math.radians(tilt))
    x, y, z = (p[k] - centre[k] for k in range(3))
    x, y = c * x + s * y, -s * x + c * y
    q = math.sqrt((x / radii[0]) ** 2 + (y / radii[1]) ** 2 + (z / radii[2]) ** 2)
    return (q - 1.0) * min(radii)


def field(p):
    """Smooth minimum (polynomial, Quilez) of the parts' distances: < 0 inside."""
    d = ellipsoid(p, *PARTS[0])
    for part in PARTS[1:]:
        e = ellipsoid(p, *part)
        h = max(BLEND - abs(d - e), 0.0) / BLEND
        d = min(d, e) - h * h * BLEND / 4.0
    return d if d != 0.0 else 1e-12


# The six tetrahedra of a cube (corner k at offset (k & 1, k >> 1 & 1, k >> 2 & 1)), all
# around the diagonal 0-7.
TETS = [(0, 1, 3, 7), (0, 3, 2, 7), (0, 2, 6, 7), (0, 6, 4, 7), (0, 4, 5, 7), (0, 5, 1, 7)]


def main():
    h = (HI - LO) / GRID
    point = lambda i, j, k: (LO + i * h, LO + j * h, LO + k * h)
    values = {}
    for i in range(GRID + 1):
        for j in range(GRID + 1):
            for k in range(GRID + 1):
                values[i, j, k] = field(point(i, j, k))
    vertices, index, triangles = [], {}, []

    def crossing(a, b):
        key = (min(a, b), max(a, b))
        if key not in index:
            fa, fb = values[a], values[b]
            t = fa / (fa - fb)
            pa, pb = point(*a), point(*b)
            index[key] = len(vertices)
            vertices.append(tuple(pa[n] + t * (pb[n] - pa[n]) for n in range(3)))
        return index[key]

    def emit(tri, inside, outside):
        """Triangle of crossing indices, wound so its normal points from inside to outside."""
        a, b, c = (vertices[n] for n in tri)
        u = [b[n] - a[n] for n in range(3)]
        v = [c[n] - a[n] for n in range(3)]
        normal = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
        pin, pout = point(*inside), point(*outside)
        if sum(normal[n] * (pout[n] - pin[n]) for n in range(3)) < 0.0:
            tri = (tri[0], tri[2], tri[1])
        triangles.append(tri)

    for i in range(GRID):
        for j in range(GRID):
            for k in range(GRID):
                corners = [(i + (c & 1), j + (c >> 1 & 1), k + (c >> 2 & 1)) for c in range(8)]
                for tet in TETS:
                    g = [corners[c] for c in tet]
                    inn = [p for p in g if values[p] < 0.0]
                    out = [p for p in g if values[p] >= 0.0]
                    if len(inn) == 1 or len(out) == 1:
                        lone, rest = (inn[0], out) if len(inn) == 1 else (out[0], inn)
                        tri = tuple(crossing(lone, r) for r in rest)
                        i_, o_ = (lone, rest[0]) if len(inn) == 1 else (rest[0], lone)
                        emit(tri, i_, o_)
                    elif len(inn) == 2:
                        (a, b), (c, d) = inn, out
                        ac, ad, bc, bd = crossing(a, c), crossing(a, d), crossing(b, c), crossing(b, d)
                        emit((ac, ad, bd), a, c)
                        emit((ac, bd, bc), a, c)
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "bunny.obj")
    with open(path, "w") as f:
        f.write(
            "# bunny-shaped closed surface (not the Stanford scan): a smooth union of ellipsoids, "
            f"marching tetrahedra on a {GRID}^3 grid, {len(vertices)} vertices, "
            f"{len(triangles)} triangles, wound outward; made by make_bunny.py\n"
        )
        for v in vertices:
            f.write("v %.5f %.5f %.5f\n" % v)
        for t in triangles:
            f.write("f %d %d %d\n" % (t[0] + 1, t[1] + 1, t[2] + 1))
    print(f"{path}: {len(vertices)} vertices, {len(triangles)} triangles")


if __name__ == "__main__":
    main()
