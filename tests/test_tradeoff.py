import json

from failmaker.grid.tradeoff import tradeoff

TINY = dict(episodes=64, parallel_episodes=32, batch_size=64, warmup=64, hidden=(8,))


def test_tradeoff_trains_each_alpha_and_plots(tmp_path):
    res = tradeoff(
        "particle", 1, [3.0, 30.0], [0], tmp_path, workers=1, overrides=TINY, progress=False, test_episodes=20
    )
    assert [r["alpha"] for r in res["rows"]] == [3.0, 30.0]
    for a in ("3", "30"):
        cfg = json.loads((tmp_path / f"alpha-{a}" / "particle-failmaker-n1-s0" / "config.json").read_text())
        assert cfg["train"]["algo"]["alpha"] == float(a)
    assert (tmp_path / "good" / "particle-good-n1-s0" / "checkpoints" / "final.pt").exists()
    assert (tmp_path / "tradeoff.png").read_bytes()[:4] == b"\x89PNG"
    md = (tmp_path / "tradeoff.md").read_text()
    assert "| 3 |" in md and "| 30 |" in md and "command:" in md
