"""`python -m launch_scripts.fin_map [--check]`: regenerate the identified fin map.

Identifies the fin map of the packaged parameters on the exact plant
(:func:`fish_plant.fin_map.identify_fin_map`, about 10 s) and writes
``src/fish_plant/data/fin_map.json``; ``--check`` only compares it with the stored file and
exits 1 if they differ (or the stored one belongs to other parameters).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from fish_plant.fin import mean_fin_wrench
from fish_plant.fin_map import FIN_MAP_FILE, FinMap, identify_fin_map
from fish_plant.params import load_fish_params


def main(argv: list[str] | None = None) -> int:
    """Identify the map, print it against the exact cycle average, write or check it."""
    ap = argparse.ArgumentParser(prog="python -m launch_scripts.fin_map", description=__doc__)
    ap.add_argument("--check", action="store_true", help="compare with the stored file only")
    args = ap.parse_args(argv)
    params = load_fish_params()
    fmap = identify_fin_map(params)
    print("f [Hz] bias [rad] | map Fx [mN] Fy [mN] Tz [mN m] | map / cycle average (Eq 43)")
    for i, f in enumerate(fmap.freqs[1:], start=1):
        for j, b in enumerate(fmap.biases):
            w = fmap.table[i, j]
            ref = mean_fin_wrench(params, float(f), float(b))
            ratio = [w[k] / ref[k] if abs(ref[k]) > 1e-12 else float("nan") for k in range(3)]
            print(
                f"{f:4.1f} {b:6.3f} | {1e3 * w[0]:7.3f} {1e3 * w[1]:7.3f} {1e3 * w[2]:7.4f} | "
                f"{ratio[0]:.3f} {ratio[1]:.3f} {ratio[2]:.3f}"
            )
    if args.check:
        if not FIN_MAP_FILE.is_file():
            print(f"{FIN_MAP_FILE} is missing", file=sys.stderr)
            return 1
        stored = FinMap.from_json(FIN_MAP_FILE.read_text())
        same = stored.fingerprint == fmap.fingerprint and np.allclose(
            stored.table, fmap.table, rtol=1e-9, atol=1e-12
        )
        print(f"{FIN_MAP_FILE}: {'up to date' if same else 'OUT OF DATE'}")
        return 0 if same else 1
    FIN_MAP_FILE.write_text(fmap.to_json() + "\n")
    print(f"wrote {FIN_MAP_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
