"""Any highway-env vehicle class as the player (e.g. highway_env.vehicle.behavior:IDMVehicle).

Each decision rebuilds the scene on highway-env's own road (the same lanes and rocks as the
driving world), puts the player vehicle and the NPCs at their observed states, calls the
vehicle's `act()` and hands its {acceleration, steering} to the world. The vehicle is rebuilt
every simulation step (highway-env's vehicles act at the simulation rate: its steering
controller is unstable at 2 Hz), so behaviour state that highway-env keeps between steps (a lane change in
progress, MOBIL's timer) does not carry over: lane changes are off (`enable_lane_change`),
and the vehicle keeps the lane it is in.
"""

from __future__ import annotations

import numpy as np

from failmaker.errors import PlayerError


def is_highway_vehicle_class(target) -> bool:
    try:
        from highway_env.vehicle.kinematics import Vehicle
    except ImportError:
        return False
    return isinstance(target, type) and issubclass(target, Vehicle)


class HighwayVehiclePlayer:
    acts_every_substep = True  # highway-env vehicles act at the simulation rate (World.player_substep)

    def __init__(self, vehicle_class: type, target_speed: float | None = None):
        self.vehicle_class = vehicle_class
        self.target_speed = target_speed  # None: the reference speed at the current time
        self.world = None
        self._no_lane_change = "enable_lane_change" in vehicle_class.__init__.__code__.co_varnames

    def bind(self, world) -> None:
        if not hasattr(world, "highway_road"):
            raise PlayerError(f"{self.vehicle_class.__name__} is a highway-env vehicle: it drives only in a world "
                              "with a highway-env road (highway_road(); the driving world)")
        if self.world is world:
            return
        from highway_env.road.road import Road

        net, rocks = world.highway_road()
        self.world = world
        self.road = Road(network=net, vehicles=[], road_objects=rocks, np_random=np.random.RandomState(0))
        self.goal = f"n{len(world.road.segments)}"

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        if self.world is None:
            raise PlayerError(f"{self.vehicle_class.__name__}: the player was not bound to a driving world")
        from highway_env.vehicle.kinematics import Vehicle

        w = self.world
        out = np.empty((obs.shape[0], 2))
        for b, o in enumerate(obs):
            kwargs = {"heading": float(o[3]), "speed": float(o[4])}
            if self._no_lane_change:
                kwargs["enable_lane_change"] = False
            me = self.vehicle_class(self.road, np.array([o[1], o[2]]), **kwargs)
            if hasattr(me, "target_speed"):
                me.target_speed = float(self.target_speed if self.target_speed is not None else o[10])
            if hasattr(me, "plan_route_to"):
                me.plan_route_to(self.goal)
            others = []
            for j in range(w.n):
                base = 13 + 8 * j
                if o[base + 6] > 0.5:
                    v = Vehicle(self.road, np.array([o[base], o[base + 1]]), heading=float(o[base + 2]),
                                speed=float(o[base + 3]))
                    v.crashed = bool(o[base + 7] > 0.5)
                    others.append(v)
            self.road.vehicles = [me, *others]
            me.act()
            acc = float(me.action.get("acceleration", 0.0))
            steer = float(me.action.get("steering", 0.0))
            out[b] = (acc / w.accel[0], steer / w.steer[0])
        self.road.vehicles = []
        return np.clip(out, -1.0, 1.0)
