"""The bars tools/bars.py judges (issue 9's, and those the later studies added): which method, world and
N, which tables hold its seeds, and what each seed must reach."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Bar:
    """One bar: `method` at N = `npcs` in `world`, from `sources` (each seed from the first that has it)."""

    name: str
    world: str
    npcs: int
    method: str
    sources: tuple[str, ...]
    player_min: float | None = None  # player failure % >= this
    player_max: float | None = None
    npc_max: float | None = None  # each NPC's failure % <= this
    natural_min: float | None = None
    most_natural: bool = False  # FailMaker's natural % >= every rival's in the sources
    above: tuple[str, float] | None = None  # natural % >= that method's (same seed) + points
    config: dict = field(default_factory=dict)  # options the cells were asked for (player=...)
    seeds: tuple[int, ...] = (0, 1, 2)  # the seeds the bar is judged on (issue 9: 3 seeds each)


D, P = "results/driving/", "results/particle/"
X = "experiments/"  # the tables of studies (experiments/README.md)
IDM = {"player": "highway_env.vehicle.behavior:IDMVehicle"}
BARS = (
    Bar(
        "driving N=1 FailMaker: player ≥ 78 %, NPC ≤ 3.5 %",
        "driving",
        1,
        "failmaker",
        (D + "table1.json",),
        player_min=78,
        npc_max=3.5,
    ),
    Bar(
        "driving N=2 FailMaker: player ≥ 84.5 %, each NPC ≤ 3.5 %",
        "driving",
        2,
        "failmaker",
        (D + "table1.json",),
        player_min=84.5,
        npc_max=3.5,
    ),
    Bar(
        "driving N=1 Good Agent: player ≤ 10 %, NPC ≤ 5 %",
        "driving",
        1,
        "good",
        (D + "table1.json",),
        player_max=10,
        npc_max=5,
    ),
    Bar(
        "driving N=2 Good Agent: player ≤ 10 %, each NPC ≤ 5 %",
        "driving",
        2,
        "good",
        (D + "table1.json",),
        player_max=10,
        npc_max=5,
    ),
    Bar(
        "particle N=3 FailMaker: player ≥ 95 %, each NPC ≤ 3 %",
        "particle",
        3,
        "failmaker",
        (P + "table1.json",),
        player_min=95,
        npc_max=3,
    ),
    Bar(
        "particle N=5 FailMaker: natural ≥ 80 %, each NPC ≤ 5 %",
        "particle",
        5,
        "failmaker",
        (P + "n5_confirm.json",),
        natural_min=80,
        npc_max=5,
    ),
    Bar(
        "driving N=3 FailMaker: natural ≥ 80 %, each NPC ≤ 5 %",
        "driving",
        3,
        "failmaker",
        (D + "confirm_n13.json",),
        natural_min=80,
        npc_max=5,
    ),
    Bar(
        "driving N=1 FailMaker most natural of the methods with a personal reward",
        "driving",
        1,
        "failmaker",
        (D + "table1.json",),
        most_natural=True,
    ),
    Bar(
        "driving N=2 FailMaker most natural of the methods with a personal reward",
        "driving",
        2,
        "failmaker",
        (D + "table1.json",),
        most_natural=True,
    ),
    Bar(
        "particle N=1 FailMaker most natural of the methods with a personal reward",
        "particle",
        1,
        "failmaker",
        (P + "table1.json",),
        most_natural=True,
    ),
    Bar(
        "particle N=3 FailMaker most natural of the methods with a personal reward",
        "particle",
        3,
        "failmaker",
        (P + "table1.json",),
        most_natural=True,
    ),
    # the same particle cells trained again on another CPU (AMD EPYC, no AVX-512; the runs above were
    # made on an Intel one with AMX): fp32 there gives other runs, i.e. three more draws per seed
    Bar(
        "particle N=3 FailMaker: player ≥ 95 %, each NPC ≤ 3 % — runs made on a second machine",
        "particle",
        3,
        "failmaker",
        (P + "other_cpu_n3.json",),
        player_min=95,
        npc_max=3,
    ),
    Bar(
        "particle N=3 FailMaker most natural of the methods with a personal reward — runs made on a second machine",
        "particle",
        3,
        "failmaker",
        (P + "other_cpu_n3.json",),
        most_natural=True,
    ),
    Bar(
        "particle N=1 FailMaker most natural of the methods with a personal reward — runs made on a second machine",
        "particle",
        1,
        "failmaker",
        (P + "other_cpu_n1.json",),
        most_natural=True,
    ),
    # the second machine's N = 1 cells again, every method at twice the budget (budget_n1.md)
    Bar(
        "particle N=1 FailMaker most natural of the methods with a personal reward — 30000 training episodes",
        "particle",
        1,
        "failmaker",
        (X + "particle-budget/budget_n1.json",),
        most_natural=True,
    ),
    # the second machine's N = 1 and 3 cells again, every method with TD3's critics (td3.md)
    Bar(
        "particle N=1 FailMaker most natural of the methods with a personal reward — twin critics, target smoothing",
        "particle",
        1,
        "failmaker",
        (X + "td3/td3_n1.json",),
        most_natural=True,
    ),
    Bar(
        "particle N=3 FailMaker most natural of the methods with a personal reward — twin critics, target smoothing",
        "particle",
        3,
        "failmaker",
        (X + "td3/td3_n3.json",),
        most_natural=True,
    ),
    # the AdvRA methods with AdvRA paid at the failure (advra_timing.md); the others are the second machine's
    Bar(
        "particle N=1 FailMaker most natural of the methods with a personal reward — AdvRA paid at the failure",
        "particle",
        1,
        "failmaker",
        (X + "advra-timing/advra_timing.json", P + "other_cpu_n1.json"),
        most_natural=True,
    ),
    Bar(
        "particle N=3 FailMaker most natural of the methods with a personal reward — AdvRA paid at the failure",
        "particle",
        3,
        "failmaker",
        (X + "advra-timing/advra_timing.json", P + "other_cpu_n3.json"),
        most_natural=True,
    ),
    # driving N = 2 seed 0 trained again on the second machine, every method with a personal reward
    # (other_cpu_n2.md); seeds 1 and 2 were not
    Bar(
        "driving N=2 FailMaker: player ≥ 84.5 %, each NPC ≤ 3.5 % — seed 0 trained on a second machine",
        "driving",
        2,
        "failmaker",
        (D + "other_cpu_n2_s0.json",),
        player_min=84.5,
        npc_max=3.5,
        seeds=(0,),
    ),
    Bar(
        "driving N=2 FailMaker most natural of the methods with a personal reward — seed 0 trained on a second machine",
        "driving",
        2,
        "failmaker",
        (D + "other_cpu_n2_s0.json",),
        most_natural=True,
        seeds=(0,),
    ),
    # FailMaker's seed-0 cell of other_cpu_n2.md again with AdvRA paid at the failure; the rivals as there
    Bar(
        "driving N=2 FailMaker most natural of the methods with a personal reward — AdvRA paid at the failure, "
        "seed 0 trained on a second machine",
        "driving",
        2,
        "failmaker",
        (X + "advra-timing/advra_timing_n2_s0.json", D + "other_cpu_n2_s0.json"),
        most_natural=True,
        seeds=(0,),
    ),
    Bar(
        "IDMVehicle player N=1 Good Agent: each NPC ≤ 5 %",
        "driving",
        1,
        "good",
        (X + "alpha-300/idm_guards.json",),
        npc_max=5,
        config=IDM,
    ),
    Bar(
        "IDMVehicle player N=1 FailMaker, idm_alpha.md's recipe (--gamma 0.99 --noise-hold-sigma 0.3,1.0): "
        "natural ≥ Good Agent's + 30 points",
        "driving",
        1,
        "failmaker",
        (X + "alpha-300/idm_a300_s03.json", X + "alpha-300/idm_a300.json", X + "alpha-300/idm_a300_good.json"),
        above=("good", 30.0),
        config=IDM,
    ),
    Bar(
        "IDMVehicle player N=1 FailMaker, both guards (today's defaults but the confirmation): natural ≥ Good "
        "Agent's + 30 points",
        "driving",
        1,
        "failmaker",
        (X + "alpha-300/idm_guards.json",),
        above=("good", 30.0),
        config=IDM,
    ),
    Bar(
        "IDMVehicle player N=1 Good Agent, today's defaults (the confirmation too): each NPC ≤ 5 %",
        "driving",
        1,
        "good",
        (D + "idm_confirm.json",),
        npc_max=5,
        config=IDM,
    ),
    Bar(
        "IDMVehicle player N=1 FailMaker, today's defaults (the confirmation too): natural ≥ Good Agent's + 30 points",
        "driving",
        1,
        "failmaker",
        (D + "idm_confirm.json",),
        above=("good", 30.0),
        config=IDM,
    ),
)
