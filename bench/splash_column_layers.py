"""Per-layer pressure of a resting column dumped by `splash_dam_break.py --dump`.

    OMP_NUM_THREADS=2 LD_PRELOAD=$(ldconfig -p | awk '/libGLdispatch.so.0 /{print $NF; exit}') \
      bench/.venv/bin/python bench/splash_dam_break.py --unisph-scene COLUMN.json --radius 0.01 \
      --end-time 2.0 --out bench/out/column --dump bench/out/column.npz
    bench/.venv/bin/python bench/splash_column_layers.py bench/out/column.npz 0.2 0.2 0.02

Arguments: the dump, the column's width along x and z, and the particle spacing d = 2r.
COLUMN.json: the resting column of crates/unisph-scene/tests/implicit.rs (a fluid_block and a
box_container). Layers are ranked by height (one layer = the particles of a lattice plane),
the particles within two spacings of the side walls are left out, and p = (p / rho^2) rho^2 is
divided by the integral-form g m (r + 1/2) / A. SPlisHSPlasH's stored field carries a constant
scale of its own, so the last column divides by the median of the bulk layers.
"""
import sys

import numpy as np

path, wx, wz, spacing = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
d = np.load(path)
x, rho = d["position"], d["density"]
p = d["p / rho^2"] * rho**2
n = len(x)
per_layer = int(round(wx / spacing)) * int(round(wz / spacing))
rank = np.empty(n, dtype=int)
rank[np.argsort(-x[:, 1], kind="stable")] = np.arange(n)
inner = (np.abs(x[:, 0] - wx / 2) < wx / 2 - 2 * spacing) & (np.abs(x[:, 2] - wz / 2) < wz / 2 - 2 * spacing)
mass = np.median(rho) * spacing**3
expected = 9.81 * mass * (rank + 0.5) / (wx * wz)
layers = n // per_layer
ratio = np.array([(p[inner & (rank // per_layer == k)] / expected[inner & (rank // per_layer == k)]).mean()
                  for k in range(layers)])
bulk = np.median(ratio[2:-2])
print("layer from top, mean height, p / p_integral, normalised by the bulk median")
for k in range(layers):
    sel = inner & (rank // per_layer == k)
    print("%3d %.4f %.4f %.3f" % (k, x[sel, 1].mean(), ratio[k], ratio[k] / bulk))
