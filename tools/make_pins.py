"""Write tests/pins/pins.json: the pinned runs' numbers and tensor digests (tests/pins/pinned.py).
Run on the commit whose behaviour the pins hold: `python tools/make_pins.py`."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from datetime import date
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.pins.pinned import PINS, PINS_FILE, run_pin  # noqa: E402


def main() -> None:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    pins = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in PINS:
            print(f"pin {name} ...", flush=True)
            pins[name] = run_pin(name, Path(tmp))
    PINS_FILE.write_text(
        json.dumps({"made_by": commit, "date": date.today().isoformat(), "pins": pins}, indent=1, sort_keys=True) + "\n"
    )
    print(f"wrote {PINS_FILE}")


if __name__ == "__main__":
    main()
