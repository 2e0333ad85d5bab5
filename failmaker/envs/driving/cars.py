"""Cars as highway-env moves and collides them, elementwise on (B, A) arrays: the kinematic
bicycle model of `Vehicle.step` and the rectangle contacts of `utils.are_polygons_intersecting`
(car with car, car with rock). tests/test_driving.py checks both against highway-env's objects."""

from __future__ import annotations

import math

import numpy as np

from failmaker.envs.driving.road import CAR_LENGTH, CAR_WIDTH, MAX_SPEED, _wrap, rectangles_intersect


def bicycle_step(x, y, heading, speed, acc, steer, crashed, present, dt: float):
    """highway-env Vehicle.step on every present car (crashed ones brake to a stop); returns the
    new (x, y, heading, speed), absent cars unchanged."""
    steer = np.where(crashed, 0.0, steer)
    acc = np.where(crashed, -1.0 * speed, acc)
    acc = np.where(speed > MAX_SPEED, np.minimum(acc, 1.0 * (MAX_SPEED - speed)), acc)
    beta = np.arctan(1 / 2 * np.tan(steer))
    nx = x + speed * np.cos(heading + beta) * dt
    ny = y + speed * np.sin(heading + beta) * dt
    nh = heading + speed * np.sin(beta) / (CAR_LENGTH / 2) * dt
    nv = np.maximum(speed + acc * dt, 0.0)  # cars here do not reverse
    return (
        np.where(present, nx, x),
        np.where(present, ny, y),
        np.where(present, nh, heading),
        np.where(present, nv, speed),
    )


def car_contacts(x, y, heading, present, pairs) -> np.ndarray:
    """(B, A, A) contact among present cars; `pairs` the (i < j) index pairs. The exact rectangle
    test runs only on pairs closer than a car's diagonal."""
    B, A = x.shape
    touch = np.zeros((B, A, A), dtype=bool)
    i, j = pairs
    near = np.hypot(x[:, i] - x[:, j], y[:, i] - y[:, j]) < math.hypot(CAR_LENGTH, CAR_WIDTH)
    near &= present[:, i] & present[:, j]
    b, p = np.nonzero(near)
    if b.size:
        ii, jj = i[p], j[p]
        hit = rectangles_intersect(
            x[b, ii],
            y[b, ii],
            heading[b, ii],
            CAR_LENGTH,
            CAR_WIDTH,
            x[b, jj],
            y[b, jj],
            heading[b, jj],
            CAR_LENGTH,
            CAR_WIDTH,
        )
        touch[b[hit], ii[hit], jj[hit]] = True
        touch[b[hit], jj[hit], ii[hit]] = True
    return touch


def rock_contacts(x, y, heading, s, d, road_h, present, road, cfg) -> np.ndarray:
    """(B, A) contact of present cars with the rocks of `road`. Only cars whose outline can reach
    beyond the right edge are tested, against the two rocks next to them by arc length s."""
    rock = np.zeros(x.shape, dtype=bool)
    err = np.abs(_wrap(heading - road_h))
    reach = CAR_WIDTH / 2 + CAR_LENGTH / 2 * np.minimum(err, 1.0) + 0.5  # lateral half-extent, generous
    inner = cfg.rock_offset - cfg.rock_size / 2  # |d| where the rocks begin
    b, a = np.nonzero(present & (d - reach < -inner))
    if b.size:
        k0 = np.floor((s[b, a] - road.rock_s[0]) / cfg.rock_spacing).astype(np.int64)
        for off in (0, 1):
            k = np.clip(k0 + off, 0, road.rock_s.size - 1)
            hit = rectangles_intersect(
                x[b, a],
                y[b, a],
                heading[b, a],
                CAR_LENGTH,
                CAR_WIDTH,
                road.rock_x[k],
                road.rock_y[k],
                road.rock_h[k],
                cfg.rock_size,
                cfg.rock_size,
            )
            rock[b[hit], a[hit]] = True
    return rock
