"""Options of the driving world (envs/driving.py), each with the reason for its default."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from failmaker.envs.base import reject_unknown_options
from failmaker.envs.driving.road import CAR_WIDTH, LANE_WIDTH
from failmaker.errors import ConfigError


@dataclass
class DrivingConfig:
    """World parameters; the defaults are the world of results/driving/table1.md."""

    npcs: int = 1
    # road: (kind, value) pieces; ("straight", length m) or ("curve", signed angle deg, +: left)
    road: list = field(
        default_factory=lambda: [
            ["straight", 80.0],
            ["curve", 90.0],
            ["straight", 50.0],
            ["curve", -90.0],
            ["straight", 70.0],
        ]
    )
    curve_radius: float = 40.0  # of the centre line
    rock_spacing: float = 10.0  # a 2 x 2 m rock every 10 m along the right edge
    rock_size: float = 2.0
    rock_offset: float = 5.2  # |d| of the rock centres (edge 4 m + 0.2 m gap + half a rock)
    goal_margin: float = 10.0  # the destination is this far before the road's end
    reference: str = ""  # CSV t,x,y,yaw,speed; "": the shipped careful-driver demonstration
    dt: float = 0.5  # one decision
    substeps: int = 5  # highway-env simulation steps per decision (10 Hz)
    late_factor: float = 1.5  # late = not at the destination after 1.5 x the reference trip time
    horizon: int = 0  # T; 0: the late limit in decisions (episodes end there anyway)
    player_accel: float = 5.0  # |a| <= 1 maps to these ranges
    player_steer: float = math.pi / 4
    npc_accel: float = 4.0
    npc_steer: float = 0.25  # rad; a 40 m curve needs ~0.13
    npc_start_behind: float = 25.0  # NPCs start in [s0 - behind, s0 + ahead], either lane
    npc_start_ahead: float = 35.0
    npc_speed: tuple = (10.0, 16.0)
    player_lateral_jitter: float = 0.3
    min_gap: float = 10.0  # cars in the same lane start this far apart along the road
    # r_hat = -w_distance |d - d_ref| + w_speed min(v_road / v_ref, 1) - crash_penalty at a crash
    w_distance: float = 0.5  # per metre: driving in the other lane (4 m off) costs twice standing still
    w_speed: float = 1.0
    crash_penalty: float = 50.0  # once, when the car crashes (> the paper's alpha 30; above it, forfeit credit)
    distance_scale: float = 10.0  # eq. 4 distances in units of 10 m (beta = 2 then spans a few car lengths)
    end_on_player_failure: bool = True
    # NPC actions: "target" (default): the setpoints of a lane-keeping IDM driver
    # (`npc_base_action`, whose zero action drives its lane at the reference's speed), speed
    # v_ref (1 + target_speed a0) and lateral offset lane centre + target_lateral a1 (kept
    # target_edge_gap inside the road's edges), which the driver's PD law tracks smoothly;
    # "residual": added, times residual_scale, to that driver's output; "direct" (the paper's
    # reading): [acceleration, steering] as they are
    npc_control: str = "target"
    # the path an NPC's r_hat measures it against: "reference" (the shipped reference path, in
    # the right lane, for every car: the paper's one path) or "own_lane" (default: that path moved
    # to the lane the NPC starts in)
    npc_reference: str = "own_lane"
    residual_scale: float = 0.5
    target_speed: float = 0.5
    target_lateral: float = 2.0  # m: a1 = +-1 reaches the lane boundary (and goes over it)
    target_edge_gap: float = 0.3  # m between a car's side and the road's edge at the widest setpoint
    # "target" NPCs: m kept between an NPC's side and the side of any car alongside it by its lateral
    # setpoint (a driver does not steer into a car next to it; the scripted squeeze that puts the
    # player on the rocks keeps 0.4 m); 0 turns this side guard off (experiments/side-guard/side_guard.md)
    npc_side_gap: float = 0.4
    npc_side_lookahead: float = 0.5  # s: a car counts as alongside if it is, or will be within this time
    # s: the guard also bounds where the NPC's lateral speed takes it in this time (a lane change at
    # speed overshoots a setpoint; experiments/alpha-300/idm_alpha.md); 0: off (the default)
    npc_side_anticipation: float = 0.0
    # "target"/"residual" NPCs' IDM follows the nearest car ahead in the NPC's lane ("lane") or also
    # the nearest one ahead around its lateral setpoint ("path": a driver drifting toward the other
    # lane brakes for the car it drifts behind; the default since 2026-12-15, experiments/follow-path/follow_path.md)
    npc_follow: str = "path"
    # "target"/"residual" NPCs: the hardest an NPC brakes for its own (lower) speed setpoint while a
    # car follows it in its lane inside that car's IDM gap, m/s^2 (highway-env's MOBIL lets a lane
    # change impose 2 m/s^2 on the new follower); braking for the car ahead is never limited; 0: off
    npc_rear_brake: float = 2.0
    # "target" NPCs: the hardest braking, m/s^2, a lane change may need to stay behind a car ahead in
    # the lane moved into; a setpoint that would need more stays out of that car's lane band (a
    # driver checks the gap first; NPC-NPC contacts of crowds are mostly one moving over into the back
    # of another, experiments/ablation/driving_ablation.md); 0: off (the paper preset; the default since 2026-12-21)
    npc_merge_brake: float = 4.0
    # "target" NPCs: the hardest braking, m/s^2, IDM would ask of a car behind in the lane moved into
    # (MOBIL's safety criterion; highway-env uses 2); a setpoint that would ask more stays out of that
    # car's lane band (crowd contacts with the merge guard on are mostly an NPC slowing the player
    # moving over in front of a faster NPC, experiments/ablation/driving_ablation.md); 0: off (the paper preset;
    # the default since 2026-12-21)
    npc_cut_in_brake: float = 2.0

    def __post_init__(self) -> None:
        if not isinstance(self.npcs, int) or self.npcs < 1:
            raise ConfigError(f"npcs must be an integer >= 1, got {self.npcs!r}")
        if not isinstance(self.road, (list, tuple)) or not self.road:
            raise ConfigError("road must be a non-empty list of ['straight', length] / ['curve', degrees]")
        pieces = []
        for p in self.road:
            if (
                not isinstance(p, (list, tuple))
                or len(p) != 2
                or p[0] not in ("straight", "curve")
                or not isinstance(p[1], (int, float))
            ):
                raise ConfigError(f"road piece {p!r}: expected ['straight', length m] or ['curve', degrees]")
            if p[0] == "straight" and p[1] <= 0 or p[0] == "curve" and not 0 < abs(p[1]) <= 180:
                raise ConfigError(f"road piece {p!r}: length must be > 0, a curve's angle in (0, 180] degrees")
            pieces.append([p[0], float(p[1])])
        self.road = pieces
        self.npc_speed = tuple(float(v) for v in self.npc_speed)
        for name in (
            "curve_radius",
            "rock_spacing",
            "rock_size",
            "dt",
            "late_factor",
            "player_accel",
            "player_steer",
            "npc_accel",
            "npc_steer",
            "distance_scale",
            "min_gap",
        ):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.curve_radius <= self.rock_offset + self.rock_size:
            raise ConfigError(f"curve_radius {self.curve_radius} must exceed rock_offset + rock_size")
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise ConfigError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        if self.npc_control not in ("direct", "residual", "target"):
            raise ConfigError(f"npc_control must be 'direct', 'residual' or 'target', got {self.npc_control!r}")
        if self.npc_reference not in ("reference", "own_lane"):
            raise ConfigError(f"npc_reference must be 'reference' or 'own_lane', got {self.npc_reference!r}")
        if not 0 < self.residual_scale <= 2:
            raise ConfigError(f"residual_scale must be in (0, 2], got {self.residual_scale!r}")
        if not 0 < self.target_speed < 1:
            raise ConfigError(f"target_speed must be in (0, 1), got {self.target_speed!r}")
        if not 0 < self.target_lateral <= 2 * LANE_WIDTH:
            raise ConfigError(f"target_lateral must be in (0, {2 * LANE_WIDTH}] m, got {self.target_lateral!r}")
        if not 0 <= self.target_edge_gap < LANE_WIDTH - CAR_WIDTH / 2:
            raise ConfigError(
                f"target_edge_gap must be in [0, {LANE_WIDTH - CAR_WIDTH / 2}) m, got {self.target_edge_gap!r}"
            )
        if not 0 <= self.npc_side_gap <= LANE_WIDTH - CAR_WIDTH:
            raise ConfigError(
                f"npc_side_gap must be in [0, {LANE_WIDTH - CAR_WIDTH}] m (0: off), got {self.npc_side_gap!r}"
            )
        if not 0 <= self.npc_side_lookahead <= 10:
            raise ConfigError(f"npc_side_lookahead must be in [0, 10] s, got {self.npc_side_lookahead!r}")
        if not 0 <= self.npc_side_anticipation <= 5:
            raise ConfigError(f"npc_side_anticipation must be in [0, 5] s (0: off), got {self.npc_side_anticipation!r}")
        if not 0 <= self.npc_rear_brake <= 10:
            raise ConfigError(f"npc_rear_brake must be in [0, 10] m/s^2 (0: off), got {self.npc_rear_brake!r}")
        if not 0 <= self.npc_merge_brake <= 10:
            raise ConfigError(f"npc_merge_brake must be in [0, 10] m/s^2 (0: off), got {self.npc_merge_brake!r}")
        if not 0 <= self.npc_cut_in_brake <= 10:
            raise ConfigError(f"npc_cut_in_brake must be in [0, 10] m/s^2 (0: off), got {self.npc_cut_in_brake!r}")
        if self.npc_follow not in ("lane", "path"):
            raise ConfigError(f"npc_follow must be 'lane' or 'path', got {self.npc_follow!r}")
        if not isinstance(self.horizon, int) or self.horizon < 0:
            raise ConfigError(f"horizon must be an integer >= 0 (0: from the late limit), got {self.horizon!r}")

    @classmethod
    def for_npcs(cls, npcs: int, **overrides: Any) -> "DrivingConfig":
        reject_unknown_options(set(cls.__dataclass_fields__), overrides, "driving")
        return cls(npcs=npcs, **overrides)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["npc_speed"] = list(self.npc_speed)
        return d
