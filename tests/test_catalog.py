import copy
import subprocess
import sys
import xml.etree.ElementTree as ET
from types import SimpleNamespace

import numpy as np

from failmaker.analysis.catalog import _verdict, cluster, junit_xml
from failmaker.evaluation.scenarios import build_records, validate, write_scenarios
from failmaker.training.setup import make_config
from tests.helpers import pincer, rammer_and_bystander

SIDESTEP = """
import numpy as np
class Sidestep:
    def act_batch(self, obs):
        return np.tile([-0.3, 0.0], (obs.shape[0], 1))
"""


def records_of(world, player, ep, first_index=0):
    run = SimpleNamespace(
        world=world,
        player=player,
        agent=SimpleNamespace(act=None),
        path="hand-built",
        episode=0,
        cfg=make_config(npcs=world.n, K=2, ci_mode="replay"),
    )  # hand-built: no policy
    return [validate(r) for r in build_records(run, ep, np.arange(first_index, first_index + 1), 2019)]


def jitter(r, k, dx):
    r = copy.deepcopy(r)
    r["id"] = f"{r['id']}-{k}"
    r["states"]["px"] = [[x + dx for x in row] for row in r["states"]["px"]]
    return r


def test_different_failures_land_in_different_modes_near_duplicates_merge():
    ram = records_of(*rammer_and_bystander())[0]
    pin = records_of(*pincer(), first_index=1)[0]
    assert ram["failure"]["kind"] == "wall" and ram["contributors"]["classes"] == [1, 0]
    assert pin["failure"]["kind"] == "npc" and pin["contributors"]["classes"] == [2, 2]
    records = [jitter(ram, k, 0.01 * k) for k in range(3)] + [jitter(pin, k, -0.01 * k) for k in range(4)]
    modes = cluster(records)
    assert sorted(len(m.members) for m in modes) == [3, 4]
    assert {m.kind for m in modes} == {"wall", "npc"}
    far = jitter(ram, 9, 1.2)  # the same kind of failure on the other side of the arena: its own mode
    assert len(cluster(records + [far])) == 3


def test_regress_exit_codes_and_junit(tmp_path):
    world, player, ep = rammer_and_bystander()
    folder = write_scenarios(tmp_path / "scenarios", records_of(world, player, ep))
    (tmp_path / "sidestep.py").write_text(SIDESTEP)
    base = [sys.executable, "-m", "failmaker.cli", "regress", str(folder)]
    same = subprocess.run(
        base + ["--player", "failmaker.players.particle:GoalSeeker", "--junit", str(tmp_path / "same.xml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert same.returncode == 1 and "0 now pass, 1 still fail" in same.stdout
    suite = ET.parse(tmp_path / "same.xml").getroot()
    assert suite.get("tests") == "1" and suite.get("failures") == "1"
    assert suite.find("testcase/failure") is not None
    fixed = subprocess.run(
        base + ["--player", f"{tmp_path / 'sidestep.py'}:Sidestep", "--junit", str(tmp_path / "fixed.xml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert fixed.returncode == 0, fixed.stdout + fixed.stderr
    assert "1 now pass, 0 still fail" in fixed.stdout
    suite = ET.parse(tmp_path / "fixed.xml").getroot()
    assert suite.get("failures") == "0" and suite.find("testcase/failure") is None


def test_regress_reports_other_failures():
    world, player, ep = rammer_and_bystander()
    r = records_of(world, player, ep)[0]
    r2 = copy.deepcopy(r)
    r2["failure"]["step"] = 3  # pretend it used to fail earlier
    assert _verdict(r2, True, 7, "wall").outcome == "other failure"
    assert _verdict(r2, True, 3, "wall").outcome == "same failure"
    assert _verdict(r2, False, None, None).outcome == "passes"
    xml = junit_xml([_verdict(r2, True, 7, "wall")], "p:P")
    assert 'failures="1"' in xml and "other failure" in xml


def test_catalog_tells_who_closed_the_gap():
    from failmaker.analysis.catalog import _pct_true, npc_drove_in

    rec = lambda px: {"failure": {"step": 0, "touched": [1]}, "states": {"px": px, "py": [[0, 0], [0, 0]]}}
    assert npc_drove_in(rec([[0, 0.2], [0, 0.1]])) is True  # the NPC came to the player
    assert npc_drove_in(rec([[0, 0.2], [0.1, 0.2]])) is False  # the player went to the NPC
    assert npc_drove_in({"failure": {"step": 0, "touched": []}, "states": {}}) is None  # a wall failure
    assert _pct_true([True, False, None, True]) == 66.7 and _pct_true([None]) is None
