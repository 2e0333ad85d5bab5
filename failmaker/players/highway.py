"""Any highway-env vehicle class as the player (e.g. highway_env.vehicle.behavior:IDMVehicle).

Each decision rebuilds the scene on highway-env's own road (the same lanes and rocks as the
driving world), puts the player vehicle and the NPCs at their observed states, calls the
vehicle's `act()` and hands its {acceleration, steering} to the world. The vehicle is rebuilt
every simulation step (highway-env's vehicles act at the simulation rate: its steering
controller is unstable at 2 Hz), so behaviour state that highway-env keeps between steps (a lane change in
progress, MOBIL's timer) does not carry over: lane changes are off (`enable_lane_change`),
and the vehicle keeps the lane it is in.

Rebuilding the scene is most of a rollout's time, so three lookups are made cheaper without
changing any result (tests/test_driving.py compares with highway-env's own objects): an NPC's
closest lane is looked up only if the player's rule reads it, the player's own closest lane is
searched among the lanes that can be closest, and the search for the vehicle ahead and behind on
a lane visits only the rocks that can be the nearest (rocks do not move).
"""

from __future__ import annotations

import numpy as np

from failmaker.errors import PlayerError

_UNSET = object()
_CLASSES = None  # _fast_classes(), once built


def is_highway_vehicle_class(target) -> bool:
    try:
        from highway_env.vehicle.kinematics import Vehicle
    except ImportError:
        return False
    return isinstance(target, type) and issubclass(target, Vehicle)


def _fast_classes():
    """(RoadNetwork with a pruned closest-lane search, Road that searches only the nearest rocks, Vehicle
    with a lazily looked-up lane), built on first use so that importing the players does not import
    highway-env."""
    global _CLASSES
    if _CLASSES is not None:
        return _CLASSES
    from highway_env.road.lane import CircularLane, StraightLane
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.kinematics import Vehicle

    class PrunedNetwork(RoadNetwork):
        """RoadNetwork whose get_closest_lane_index evaluates highway-env's distance_with_heading only on
        lanes that can beat the best one found so far.

        For straight and circular lanes |lateral| + longitudinal overshoot (+ a heading term >= 0) is
        at least the Euclidean distance to the nearest point of the lane's centre line, and every such
        point lies within half a sample step of a centre-line sample: so (distance to the nearest
        sample - half a step) bounds a lane's distance from below. Lanes are tried by that bound, and
        the first lane (highway-env's order) of least distance wins, as np.argmin picks it.
        """

        STEP = 1.0  # m between centre-line samples

        @classmethod
        def of(cls, net: RoadNetwork) -> RoadNetwork:
            lanes = list(net.lanes_dict().items())  # the order get_closest_lane_index goes through
            if not lanes or any(type(lane) not in (StraightLane, CircularLane) for _, lane in lanes):
                return net  # the bound is shown for these two lane kinds only
            out = cls()
            out.graph = net.graph
            out._indexes = [index for index, _ in lanes]
            out._lanes = [lane for _, lane in lanes]
            m = max(2, int(np.ceil(max(lane.length for _, lane in lanes) / cls.STEP)) + 1)
            out._samples = np.array(
                [[lane.position(s, 0.0) for s in np.linspace(0.0, lane.length, m)] for _, lane in lanes]
            )  # (L, m, 2)
            out._slack = np.array([lane.length / (m - 1) / 2.0 for _, lane in lanes]) + 1e-6
            return out

        def get_closest_lane_index(self, position, heading=None):
            gap = np.sqrt(((self._samples - np.asarray(position, dtype=np.float64)) ** 2).sum(axis=2)).min(axis=1)
            bound = gap - self._slack
            best, best_i = np.inf, -1
            for i in np.argsort(bound, kind="stable"):
                if bound[i] > best:
                    break
                d = self._lanes[i].distance_with_heading(position, heading)
                if d < best or (d == best and i < best_i):
                    best, best_i = d, i
            return self._indexes[best_i]

    class RockIndexedRoad(Road):
        """Road whose neighbour_vehicles skips the rocks that cannot be the nearest ahead or behind.

        Per lane, the rocks on it (highway-env's own on_lane test, margin 1) and their longitudinal
        coordinates are computed once; a search keeps, in their original order, only the rocks at
        the smallest coordinate >= s and at the largest < s, so highway-env's loop and its tie
        rules pick the same object as over all rocks.
        """

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._rocks, self._by_lane = self.objects, {}  # the adapter never changes its rocks

        def _on_lane(self, lane_index, lane):
            if lane_index not in self._by_lane:
                rows = []
                for j, o in enumerate(self._rocks):
                    s_o, lat_o = lane.local_coordinates(o.position)
                    if lane.on_lane(o.position, s_o, lat_o, margin=1):
                        rows.append((j, s_o))
                self._by_lane[lane_index] = rows
            return self._by_lane[lane_index]

        def neighbour_vehicles(self, vehicle, lane_index=None):
            index = lane_index or vehicle.lane_index
            if not index or self.neighbour_vehicles_connected_lanes or self.objects is not self._rocks:
                return super().neighbour_vehicles(vehicle, lane_index)
            lane = self.network.get_lane(index)
            s = lane.local_coordinates(vehicle.position)[0]
            rows = self._on_lane(index, lane)
            ahead = [s_o for _, s_o in rows if s <= s_o]
            behind = [s_o for _, s_o in rows if s_o < s]
            keep = {min(ahead)} if ahead else set()
            if behind:
                keep.add(max(behind))
            everything = self.objects
            self.objects = [self._rocks[j] for j, s_o in rows if s_o in keep]
            try:
                return super().neighbour_vehicles(vehicle, lane_index)
            finally:
                self.objects = everything

    class ObservedVehicle(Vehicle):
        """An NPC as the player sees it: its closest lane is looked up on first read, not when built."""

        def __init__(self, road, position, heading, speed):
            super().__init__(None, position, heading=heading, speed=speed)
            self.road, self._lane_index, self._lane = road, _UNSET, _UNSET

        @property
        def lane_index(self):
            if self._lane_index is _UNSET:
                self._lane_index = self.road.network.get_closest_lane_index(self.position, self.heading)
            return self._lane_index

        @lane_index.setter
        def lane_index(self, value):
            self._lane_index = value

        @property
        def lane(self):
            if self._lane is _UNSET:
                self._lane = self.road.network.get_lane(self.lane_index)
            return self._lane

        @lane.setter
        def lane(self, value):
            self._lane = value

    _CLASSES = (PrunedNetwork, RockIndexedRoad, ObservedVehicle)
    return _CLASSES


class HighwayVehiclePlayer:
    acts_every_substep = True  # highway-env vehicles act at the simulation rate (World.player_substep)

    def __init__(self, vehicle_class: type, target_speed: float | None = None, fast: bool = True):
        self.vehicle_class = vehicle_class
        self.target_speed = target_speed  # None: the reference speed at the current time
        self.fast = fast  # False: highway-env's own Road and Vehicle (the reference the fast path is checked against)
        self.world = None
        self._no_lane_change = "enable_lane_change" in vehicle_class.__init__.__code__.co_varnames

    def bind(self, world) -> None:
        if not hasattr(world, "highway_road"):
            raise PlayerError(
                f"{self.vehicle_class.__name__} is a highway-env vehicle: it drives only in a world "
                "with a highway-env road (highway_road(); the driving world)"
            )
        if self.world is world:
            return
        from highway_env.road.road import Road
        from highway_env.vehicle.kinematics import Vehicle

        net, rocks = world.highway_road()
        if self.fast:
            network_class, road_class, self._other_class = _fast_classes()
            net = network_class.of(net)
        else:
            road_class, self._other_class = Road, Vehicle
        self.world = world
        self.road = road_class(network=net, vehicles=[], road_objects=rocks, np_random=np.random.RandomState(0))
        self.goal = f"n{len(world.road.segments)}"

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        if self.world is None:
            raise PlayerError(f"{self.vehicle_class.__name__}: the player was not bound to a driving world")
        w, other = self.world, self._other_class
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
                    v = other(
                        self.road,
                        np.array([o[base], o[base + 1]]),
                        heading=float(o[base + 2]),
                        speed=float(o[base + 3]),
                    )
                    v.crashed = bool(o[base + 7] > 0.5)
                    others.append(v)
            self.road.vehicles = [me, *others]
            me.act()
            acc = float(me.action.get("acceleration", 0.0))
            steer = float(me.action.get("steering", 0.0))
            out[b] = (acc / w.accel[0], steer / w.steer[0])
        self.road.vehicles = []
        return np.clip(out, -1.0, 1.0)
