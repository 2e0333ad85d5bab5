"""experiments/ablation/driving_ablation.md: what each naturalness option does to Good Agent and FailMaker.

    python experiments/ablation/ablation.py --variants residual residual-lr --seeds 0 1
    python experiments/ablation/ablation.py --table-only --variants paper residual residual-lr

One `failmaker sweep --methods good failmaker --npcs 1 2` per variant (a re-run skips
finished cells); each row adds one change to the row it names as its base.
"""

from __future__ import annotations

import argparse
import datetime as dt
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

from failmaker.config.hardware import describe
from failmaker.evaluation.evaluate import saved_evaluation
from failmaker.io import write_text


def natural_long(*extra: str, credit: str = "forfeit", episodes: int = 5000) -> list[str]:
    """--config values of variant natural-long (the driving defaults of 2026-12-14, alpha 100), then `extra`."""
    return [
        "actor_zero_init=true",
        "alpha=100",
        f"failed_npc_credit={credit}",
        "select_every=250",
        "select_npc_penalty=1",
        f"episodes={episodes}",
        *extra,
    ]


OWN_LANE_TARGET = ["npc_control=target", "npc_reference=own_lane"]  # --world-opt of the natural-* variants
WARM_N1 = "runs/ablation/natural-long-n1/runs/driving-failmaker-n1-s{seed}"  # natural-long's N = 1 runs
IDM_PLAYER = 'player="highway_env.vehicle.behavior:IDMVehicle"'

# name: (what changes, --config options, --world-opt options)
VARIANTS: dict[str, tuple[str, list[str], list[str]]] = {
    "paper": ("the paper's configuration (direct [acceleration, steering] actions)", [], []),
    "default": (
        "today's defaults: the runs of `failmaker reproduce --world driving --seeds 0 1 2` "
        "(runs/reproduce-driving; not run by this script)",
        [],
        [],
    ),
    "residual": (
        "NPC action = 0.5 x residual on a lane-keeping IDM driver; actors start at the zero action",
        ["actor_zero_init=true"],
        ["npc_control=residual"],
    ),
    "residual-lr": ("residual, and lr 1e-3", ["actor_zero_init=true", "lr=0.001"], ["npc_control=residual"]),
    "residual-explore": (
        "residual, and exploration noise per dimension in physical units: sigma 0.6 on "
        "acceleration (1.2 m/s^2 after the 0.5 scale), 0.1 on steering (0.0125 rad, which a car survives)",
        ["actor_zero_init=true", "noise_sigma=[0.6,0.1]"],
        ["npc_control=residual"],
    ),
    "direct-steer-noise": (
        "direct actions, exploration noise per dimension: sigma 0.2 on acceleration, 0.05 on steering (0.0125 rad)",
        ["noise_sigma=[0.2,0.05]"],
        [],
    ),
    "residual-full": (
        "residual-explore with residual_scale 1 (the policy can undo the base driver entirely)",
        ["actor_zero_init=true", "noise_sigma=[0.6,0.1]"],
        ["npc_control=residual", "residual_scale=1.0"],
    ),
    "target": (
        "NPC action = setpoints of the same lane-keeping IDM driver: speed v_ref (1 + 0.5 a0), lateral "
        "offset lane centre + 2 m a1 (kept 0.3 m inside the road); actors start at the zero action",
        ["actor_zero_init=true"],
        ["npc_control=target"],
    ),
    "target-ou": (
        "target, and exploration noise correlated in time (AR(1), rho 0.9: a deviation is held ~10 "
        "steps, 5 s, the same sigma)",
        ["actor_zero_init=true", "noise_correlation=0.9"],
        ["npc_control=target"],
    ),
    "target-ou-anchor": (
        "target-ou, and an actor penalty 0.5 |Q| a^2 toward the zero action (the driver)",
        ["actor_zero_init=true", "noise_correlation=0.9", "actor_anchor=0.5"],
        ["npc_control=target"],
    ),
    "target-own": (
        "target, and each NPC's r_hat measured against the reference path moved to the lane it starts "
        "in (npc_reference=own_lane; the shipped path runs in the right lane, the player's)",
        ["actor_zero_init=true"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "target-boot": (
        "target, and the player's failure ends the episode as a time limit does for the NPCs' value "
        "(player_failure_end=bootstrap: causing a failure no longer forfeits the r_hat the NPC would "
        "have earned until T)",
        ["actor_zero_init=true", "player_failure_end=bootstrap"],
        ["npc_control=target"],
    ),
    "target-own-boot": (
        "target-own and target-boot together",
        ["actor_zero_init=true", "player_failure_end=bootstrap"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "target-own-a100": (
        "target-own, alpha 100 and forfeit (an NPC that failed earns no adversarial reward, so a "
        "larger alpha never pays a crash)",
        ["actor_zero_init=true", "alpha=100", "failed_npc_credit=forfeit"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "target-own-ou-a100": (
        "target-own-a100, and the AR(1) noise of target-ou",
        ["actor_zero_init=true", "alpha=100", "failed_npc_credit=forfeit", "noise_correlation=0.9"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "target-ou-a100": (
        "target-ou, alpha 100 and forfeit",
        ["actor_zero_init=true", "alpha=100", "failed_npc_credit=forfeit", "noise_correlation=0.9"],
        ["npc_control=target"],
    ),
    "target-ou-lr": (
        "target-ou, and lr 1e-3",
        ["actor_zero_init=true", "noise_correlation=0.9", "lr=0.001"],
        ["npc_control=target"],
    ),
    "target-own-ou-a100-lr": (
        "target-own-ou-a100, and lr 1e-3",
        ["actor_zero_init=true", "alpha=100", "failed_npc_credit=forfeit", "noise_correlation=0.9", "lr=0.001"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "natural": (
        "target-own-a100, and the checkpoint chosen on 200 held-out initial states every 250 episodes "
        "(select_every=250)",
        ["actor_zero_init=true", "alpha=100", "failed_npc_credit=forfeit", "select_every=250"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "natural-pen": (
        "natural, and the validation score natural failure % less the % of validation episodes with an "
        "NPC failure (select_npc_penalty=1)",
        ["actor_zero_init=true", "alpha=100", "failed_npc_credit=forfeit", "select_every=250", "select_npc_penalty=1"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "natural-long-nopen": (
        "natural, trained 5000 episodes (PS-RBP's eta switch at 2500 used)",
        ["actor_zero_init=true", "alpha=100", "failed_npc_credit=forfeit", "select_every=250", "episodes=5000"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "natural-long": (
        "natural-pen, trained 5000 episodes (the driving defaults of 2026-12-14, alpha 100)",
        natural_long(),
        OWN_LANE_TARGET,
    ),
    "natural-long-upe2": (
        "natural-long, and 2 network updates per training episode (updates_per_episode=2)",
        natural_long("updates_per_episode=2"),
        OWN_LANE_TARGET,
    ),
    "natural-10k": ("natural-long, trained 10000 episodes", natural_long(episodes=10000), OWN_LANE_TARGET),
    "natural-long-lr1e-3": (
        "natural-long, and lr 1e-3 (the paper's 1e-2 for actor and critic)",
        natural_long("lr=0.001"),
        OWN_LANE_TARGET,
    ),
    "natural-long-lr3e-3": ("natural-long, and lr 3e-3", natural_long("lr=0.003"), OWN_LANE_TARGET),
    "natural-long-share": (
        "natural-long, and one actor network shared by the NPCs (share_actor: each NPC's own "
        "egocentric observation in, critics still one per NPC)",
        natural_long("share_actor=true"),
        OWN_LANE_TARGET,
    ),
    "natural-10k-share": (
        "natural-10k and natural-long-share together",
        natural_long("share_actor=true", episodes=10000),
        OWN_LANE_TARGET,
    ),
    "natural-long-td3": (
        "natural-long, and TD3's twin critics with target-policy smoothing (twin_critics, target_noise=0.2)",
        natural_long("twin_critics=true", "target_noise=0.2"),
        OWN_LANE_TARGET,
    ),
    "natural-long-revert": (
        "natural-long, and a validation more than 10 points below the best so far sends the "
        "learner back to the best policy (revert_below=10)",
        natural_long("revert_below=10"),
        OWN_LANE_TARGET,
    ),
    "natural-long-alr1e-3": (
        "natural-long, and the actors' learning rate 1e-3 (actor_lr; the critics keep 1e-2)",
        natural_long("actor_lr=0.001"),
        OWN_LANE_TARGET,
    ),
    "natural-long-hold": (
        "natural-long, and an exploration offset drawn once per episode and NPC and held for "
        "the whole episode, sigma 0.3 (noise_hold_sigma=0.3)",
        natural_long("noise_hold_sigma=0.3"),
        OWN_LANE_TARGET,
    ),
    "natural-long-warm": (
        "natural-long, and the NPC actors started from the same seed's natural-long N = 1 run "
        "(warm_start; the other NPC's features at zero weight)",
        natural_long(f'warm_start="{WARM_N1}"'),
        OWN_LANE_TARGET,
    ),
    "natural-long-warm-delay": (
        "natural-long-warm, and 1000 critic-only updates before the actors learn (actor_delay=1000)",
        natural_long(f'warm_start="{WARM_N1}"', "actor_delay=1000"),
        OWN_LANE_TARGET,
    ),
    "natural-long-warm-delay-alr1e-4": (
        "natural-long-warm-delay, and the actors' learning rate 1e-4 (actor_lr)",
        natural_long(f'warm_start="{WARM_N1}"', "actor_delay=1000", "actor_lr=0.0001"),
        OWN_LANE_TARGET,
    ),
    "natural-long-warm-delay-alr1e-3": (
        "natural-long-warm-delay, and the actors' learning rate 1e-3 (actor_lr)",
        natural_long(f'warm_start="{WARM_N1}"', "actor_delay=1000", "actor_lr=0.001"),
        OWN_LANE_TARGET,
    ),
    "natural-long-warm-anchor": (
        "natural-long-warm-delay, and an actor penalty 0.5 |Q| (a - the started policy's "
        "a)^2 (actor_anchor=0.5 with warm_start)",
        natural_long(f'warm_start="{WARM_N1}"', "actor_delay=1000", "actor_anchor=0.5"),
        OWN_LANE_TARGET,
    ),
    "natural-long-warm-anchor0.1": (
        "natural-long-warm-anchor with actor_anchor=0.1",
        natural_long(f'warm_start="{WARM_N1}"', "actor_delay=1000", "actor_anchor=0.1"),
        OWN_LANE_TARGET,
    ),
    "natural-long-fall": (
        "natural-long, and a failure episode in which any NPC failed pays no NPC (failed_npc_credit=forfeit_all)",
        natural_long(credit="forfeit_all"),
        OWN_LANE_TARGET,
    ),
    "natural-a200": (
        "natural with alpha 200",
        ["actor_zero_init=true", "alpha=200", "failed_npc_credit=forfeit", "select_every=250"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "target-own-a100-keep": (
        "target-own with alpha 100, a failed NPC keeps its adversarial reward (the paper's credit)",
        ["actor_zero_init=true", "alpha=100"],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "natural-idm": (
        "natural, with highway-env's IDMVehicle (IDM + MOBIL) as the player under test",
        [
            "actor_zero_init=true",
            "alpha=100",
            "failed_npc_credit=forfeit",
            "select_every=250",
            'player="highway_env.vehicle.behavior:IDMVehicle"',
        ],
        ["npc_control=target", "npc_reference=own_lane"],
    ),
    "natural-long-idm": (
        "natural-long (alpha 100), with highway-env's IDMVehicle as the player under test",
        natural_long(IDM_PLAYER),
        OWN_LANE_TARGET,
    ),
    "natural-long-idm-lat4": (
        "natural-long-idm, and setpoints up to 4 m off the lane centre (target_lateral=4: an NPC may change lanes)",
        natural_long(IDM_PLAYER),
        [*OWN_LANE_TARGET, "target_lateral=4"],
    ),
    "natural-long-idm-hold": (
        "natural-long-idm, and held exploration offsets, sigma 0.3 on the speed setpoint and "
        "0.5 on the lateral one (noise_hold_sigma=[0.3,0.5]: a lateral setpoint near the lane "
        "line, the scripted cut-in's, gets explored)",
        natural_long(IDM_PLAYER, "noise_hold_sigma=[0.3,0.5]"),
        OWN_LANE_TARGET,
    ),
    "paper-idm": (
        "the paper's configuration, with highway-env's IDMVehicle as the player under test",
        ['player="highway_env.vehicle.behavior:IDMVehicle"'],
        [],
    ),
    "direct-forfeit": (
        "the paper's direct actions, and an NPC that failed forfeits its adversarial reward",
        ["failed_npc_credit=forfeit"],
        [],
    ),
    "target-ou-forfeit": (
        "target-ou, and an NPC that failed forfeits its adversarial reward",
        ["actor_zero_init=true", "noise_correlation=0.9", "failed_npc_credit=forfeit"],
        ["npc_control=target"],
    ),
    "forfeit": (
        "an NPC that failed itself in a failure episode forfeits its adversarial reward "
        "(i* among the contributors that did not fail)",
        ["failed_npc_credit=forfeit"],
        [],
    ),
    "forfeit-select": (
        "forfeit, and the checkpoint chosen on 200 held-out initial states every 1000 episodes (select_every=1000)",
        ["failed_npc_credit=forfeit", "select_every=1000"],
        [],
    ),
    "forfeit-select-pen": (
        "forfeit-select, and the validation score natural failure % less the % of validation "
        "episodes with an NPC failure (select_npc_penalty=1)",
        ["failed_npc_credit=forfeit", "select_every=1000", "select_npc_penalty=1"],
        [],
    ),
    "forfeit-boot": (
        "forfeit, and the player's failure ends the episode as a time limit does for the NPCs' value "
        "(player_failure_end=bootstrap: with r_hat <= 0, a terminal failure would spare the NPCs the "
        "rest of the episode's negative r_hat, a bonus for contacts)",
        ["failed_npc_credit=forfeit", "player_failure_end=bootstrap"],
        [],
    ),
    "forfeit-boot-select": (
        "forfeit-boot and forfeit-select together",
        ["failed_npc_credit=forfeit", "player_failure_end=bootstrap", "select_every=1000"],
        [],
    ),
    "forfeit-select-share": (
        "forfeit-select (the particle defaults), and one actor network shared by the NPCs (share_actor)",
        ["failed_npc_credit=forfeit", "select_every=1000", "share_actor=true"],
        [],
    ),
    "forfeit-all-select": (
        "forfeit-select, and a failure episode in which any NPC failed pays no NPC (failed_npc_credit=forfeit_all)",
        ["failed_npc_credit=forfeit_all", "select_every=1000"],
        [],
    ),
    "residual-bootstrap": (
        "residual, and bootstrap at the player's failure",
        ["actor_zero_init=true", "player_failure_end=bootstrap"],
        ["npc_control=residual"],
    ),
}
METHODS = ("good", "failmaker")


def sweep_cmd(
    variant: str, n: int, seeds: list[int], root: Path, workers: int, world: str, methods: tuple[str, ...] = METHODS
) -> list[str]:
    _, cfg, wopt = VARIANTS[variant]
    # every variant is the paper's configuration plus its changes, whatever today's defaults are
    cmd = [
        "failmaker",
        "sweep",
        "--world",
        world,
        "--npcs",
        str(n),
        "--methods",
        *methods,
        "--seeds",
        *map(str, seeds),
        "--workers",
        str(workers),
        "--quiet",
        "--out",
        str(root / f"{variant}-n{n}"),
        "--preset",
        "paper",
    ]
    if cfg:
        cmd += ["--config", *cfg]
    if wopt:
        cmd += ["--world-opt", *wopt]
    return cmd


def cell(root: Path, variant: str, world: str, method: str, n: int, seeds: list[int]) -> list[dict] | None:
    out = []
    for s in seeds:
        name = f"{world}-{method}-n{n}-s{s}"
        run = root / f"{variant}-n{n}" / "runs" / name
        if variant == "default":
            run = Path(f"runs/reproduce-{world}") / name
        if (
            variant == "paper" and method == "failmaker" and not run.is_dir()
        ):  # the same runs as the precision table's bf16
            run = Path("runs/precision") / f"{world}-n{n}-bf16" / "runs" / name
        ev = saved_evaluation(run, 1000)  # (None: no evaluation there)
        if ev is not None:  # a row averages the seeds it has; its last column names them
            out.append(ev)
    return out or None


def fmt(vals) -> str:
    a = np.asarray(vals, dtype=float)
    return f"{a.mean():.1f} ({a.min():.1f}–{a.max():.1f})"


def table(root: Path, variants: list[str], world: str, seeds: list[int], npcs=(1, 2)) -> str:
    lines = [
        "| variant | method | N | player failure % | worst NPC failure % | natural failure % | player failed by | "
        "per seed: player / NPCs / natural |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v in variants:
        for n in npcs:
            for m in METHODS:
                rs = cell(root, v, world, m, n, seeds)
                if rs is None:
                    continue
                kinds = rs[0]["failure_kinds"]["player"]
                split = ", ".join(
                    f"{k} {np.mean([r['failure_kinds']['player'][k] for r in rs]):.1f}"
                    for k in kinds
                    if k not in ("npc_drove_in", "player_drove_in")
                )
                per = "; ".join(
                    f"s{r['seed']}: {r['player_failure_pct']:.1f} / "
                    f"{'+'.join(f'{x:.1f}' for x in r['npc_failure_pct'])} / {r['natural_failure_pct']:.1f}"
                    for r in rs
                )
                lines.append(
                    f"| {v} | {m} | {n} | {fmt([r['player_failure_pct'] for r in rs])} | "
                    f"{fmt([max(r['npc_failure_pct']) for r in rs])} | {fmt([r['natural_failure_pct'] for r in rs])} | "
                    f"{split} | {per} |"
                )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--world", default="driving")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runs", type=Path, default=Path("runs/ablation"))
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="where the table goes (default: with --table-only experiments/ablation/driving_ablation.md; after "
        "training runs only printed, so that a sweep of some variants never overwrites the full table)",
    )
    ap.add_argument("--table-only", action="store_true")
    ap.add_argument("--npcs", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument(
        "--paper-methods",
        nargs="+",
        default=list(METHODS),
        choices=list(METHODS),
        help="methods of the 'paper' variant (FailMaker's paper rows may come from experiments/precision/precision.md)",
    )
    args = ap.parse_args()
    if "default" in args.variants and not args.table_only:
        ap.error("the 'default' rows come from `failmaker reproduce`; use --table-only")
    cmds = [
        sweep_cmd(
            v,
            n,
            args.seeds,
            args.runs,
            args.workers,
            args.world,
            tuple(args.paper_methods) if v == "paper" else tuple(args.methods),
        )
        for v in args.variants
        for n in args.npcs
        if v != "default"
    ]
    if args.table_only:  # list the sweeps that made the rows present, with the methods they ran
        cmds = []
        for v in args.variants:
            for n in args.npcs:
                if v == "default":
                    continue
                has = lambda m, s: (args.runs / f"{v}-n{n}" / "runs" / f"{args.world}-{m}-n{n}-s{s}").exists()
                ran = tuple(m for m in METHODS if any(has(m, s) for s in args.seeds))
                seeds = [s for s in args.seeds if any(has(m, s) for m in ran)]
                if ran:
                    cmds.append(sweep_cmd(v, n, seeds, args.runs, args.workers, args.world, ran))
    if not args.table_only:
        for c in cmds:
            print("+", shlex.join(c), flush=True)
            subprocess.run(c, check=True)
    text = "\n".join(
        [
            f"# Naturalness ablation: {args.world} world",
            "",
            f"- command: `{shlex.join(['python', *sys.argv])}`",
            f"- date: {dt.date.today().isoformat()}; {describe()}; {args.workers} workers, 1 torch thread each",
            f"- seeds {args.seeds}, 1000 test episodes per run (test seed 2019); cells: mean (worst–best seed) over "
            "the seeds a "
            "row has (its last column names them; some variants were stopped after 2 seeds)",
            "- variants:",
            *[f"  - `{v}`: {VARIANTS[v][0]}" for v in args.variants],
            *(
                [
                    "- rows of `paper` methods not run here (--paper-methods) are the same configuration's bf16 runs "
                    "of "
                    "experiments/precision/precision.md (runs/precision)"
                ]
                if set(args.paper_methods) != set(METHODS)
                else []
            ),
            "- sweeps (every variant is `--preset paper` plus its changes; cells trained before the "
            "driving defaults changed resolve to the same configuration, and a re-run reuses a cell only "
            "if it does, `failmaker sweep` checks):",
            *[f"  - `{shlex.join(c)}`" for c in cmds],
            "",
            table(args.runs, args.variants, args.world, args.seeds, args.npcs),
            "",
        ]
    )
    out = args.out or (Path("experiments/ablation/driving_ablation.md") if args.table_only else None)
    if out is not None:
        write_text(out, text)
    print(text)


if __name__ == "__main__":
    main()
