"""Write the default reference trajectory Xi (failmaker/envs/driving/data/coast_reference.csv).

A careful human's drive along the centre of the right lane (the lane beside the rocks):
at most 15 m/s, at most 2.5 m/s^2 of lateral acceleration in the curves, +1.0 / -1.5 m/s^2
along the road, sampled every 0.1 s as t, x, y, yaw, speed. Run it again after changing the
default road; tests/test_driving.py checks the shipped file equals its output.

    python tools/make_reference.py [-o path.csv]
"""

import argparse
from pathlib import Path

from failmaker.envs.driving.road import DEFAULT_REFERENCE, Road, careful_reference, write_reference_csv
from failmaker.envs.driving.world import DrivingConfig

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=DEFAULT_REFERENCE)
    args = ap.parse_args()
    rows = careful_reference(Road(DrivingConfig()))
    write_reference_csv(args.output, rows)
    print(f"wrote {args.output}: {len(rows)} rows, {rows[-1][0]:.1f} s")
