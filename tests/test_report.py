import json
import re
import shutil
import subprocess
import sys

import imageio.v3 as iio
import pytest

from failmaker.training.pipeline import train
from failmaker.training.setup import make_config

TINY = dict(episodes=96, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16))
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    assert path, "the browser check needs Debian's chromium (apt-get install -y chromium; .ci/run installs it)"
    return path


@pytest.fixture(scope="module")
def report_file(tmp_path_factory):
    root = tmp_path_factory.mktemp("rep")
    runs = []
    for method in ("good", "attacker"):
        out = root / method
        train(make_config(method=method, **TINY), out, progress=False)
        runs.append(str(out))
    tr = root / "tradeoff"
    tr.mkdir()
    from failmaker.grid.tradeoff import plot

    rows = [
        {
            "alpha": a,
            "player_failure_pct": {"mean": p, "std": 1.0},
            "natural_failure_pct": {"mean": p - 5, "std": 1.0},
            "max_npc_failure_pct": {"mean": 1.0, "std": 0.5},
            "personal_reward_cost": {"mean": c, "std": 0.3},
        }
        for a, p, c in ((3, 10.0, 0.5), (30, 90.0, 3.0))
    ]
    (tr / "tradeoff.png").write_bytes(plot(rows, "test"))
    (tr / "tradeoff.json").write_text(json.dumps({"meta": {}, "rows": rows}))
    html = root / "report.html"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "failmaker.cli",
            "report",
            *runs,
            "-o",
            str(html),
            "--episodes",
            "200",
            "--tradeoff",
            str(tr),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    return root, html


def test_report_is_self_contained(report_file):
    _, html = report_file
    text = html.read_text()
    assert "<table" in text and "Failure modes" in text and "Who contributed" in text and "trade-off" in text
    srcs = re.findall(r'<img[^>]+src="([^"]+)"', text)
    assert len(srcs) >= 4 and all(s.startswith("data:image/") for s in srcs)  # nothing fetched from outside


def test_report_renders_in_headless_chromium(report_file):
    root, html = report_file
    prof = root / "chromium-profile"
    dom = subprocess.run(
        [chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={prof}", "--dump-dom", html.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dom.returncode == 0
    assert dom.stdout.count("<table") >= 4 and dom.stdout.count("<img") >= 4
    shot = root / "shot.png"
    subprocess.run(
        [
            chromium(),
            *CHROMIUM_FLAGS,
            f"--user-data-dir={prof}",
            "--window-size=1200,2000",
            f"--screenshot={shot}",
            html.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    img = iio.imread(shot)
    assert img.shape[0] >= 1000 and img.shape[1] >= 1000
    assert img[..., :3].reshape(-1, 3).std(axis=0).max() > 20  # not a blank page
    # the plots' blue and orange lines, drawn by the browser from the embedded PNGs
    px = img[..., :3].reshape(-1, 3).astype(int)
    blue = ((px[:, 2] > 150) & (px[:, 0] < 80)).sum()
    assert blue > 200
