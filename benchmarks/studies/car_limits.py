"""The car's dynamic limits measured in MuJoCo, against CarLimits' defaults.

One batched run of the car on open ground (mrdiff.sim.limits.measure_car): full throttle
straight from a reset standstill, then throttle 0 (every wheel servo targets 0 rad/s) from
top speed; and one full-steer run per throttle, whose steady last seconds give v^2 / R. Every
figure is read off positions sampled every control period with plan_dynamics' finite
differences, the ones a plan is checked with. Then the same at --periods other control
periods, for illustration (plans at those periods would be checked against those figures).
The last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.studies.car_limits   [--periods 0.06 0.14 0.28] [--nthread 1]
"""

from __future__ import annotations

import dataclasses
import json
import math
import time

from benchmarks.common import argument_parser, cpu_name
from mrdiff.sim.car import SimConfig, car_geometry
from mrdiff.sim.limits import CarLimits, CarMeasurement, measure_car


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--periods", type=float, nargs="*", default=[0.06, 0.28])
    parser.add_argument("--nthread", type=int, default=1)
    args = parser.parse_args()

    print(f"CPU: {cpu_name()}")
    geometry = car_geometry()
    sim = SimConfig(nthread=args.nthread)
    start = time.perf_counter()
    measured: CarMeasurement = measure_car(sim)
    seconds = time.perf_counter() - start
    delta = geometry.max_steer
    rear_axle = geometry.wheelbase / math.tan(delta)
    kinematic = math.hypot(rear_axle, geometry.wheelbase / 2)  # of the chassis centre
    print(
        f"control period {sim.control_period} s = {sim.substeps} physics steps of "
        f"{sim.timestep} s; rim speed {geometry.top_speed:.3f} m/s; full steer {delta} rad, "
        f"kinematic radius of the chassis centre {kinematic:.3f} m; measured in {seconds:.2f} s"
    )

    defaults, top = CarLimits(), measured.limits.top_speed
    first, last = measured.turns[0], measured.turns[-1]
    how = {
        "top_speed": "throttle 1, steer 0: mean speed over the 2 s before the stop",
        "accel_from_rest": f"throttle 1, steer 0, 0 -> {top:.2f} m/s: largest step dv/dt",
        "braking": f"throttle 0, steer 0, {top:.2f} -> 0 m/s: largest step -dv/dt",
        "lateral": f"steer 1, throttle {first.throttle:g}-{last.throttle:g} "
        f"({first.speed:.1f}-{last.speed:.1f} m/s): largest steady v^2/R",
    }
    print(f"\n{'limit':<17}{'measured':>10}{'default':>9}{'ratio':>7}   how")
    for field in dataclasses.fields(CarLimits):
        value, default = getattr(measured.limits, field.name), getattr(defaults, field.name)
        print(
            f"{field.name:<17}{value:>10.3f}{default:>9.2f}{value / default:>7.3f}   "
            f"{how[field.name]}"
        )
    print(
        f"sustained acceleration {measured.sustained_accel:.3f} m/s^2 (median step under 90 % "
        f"of top speed), 90 % of top speed after {measured.time_to_90:.2f} s, stop from top "
        f"speed in {measured.stop_distance:.2f} m"
    )

    print(
        f"\nfull steer{'':<3}{'speed':>7}{'radius':>8}{'R/R_kin':>9}{'v^2/R':>8}"
        f"{'peak step':>11}{'max tilt':>10}"
    )
    print(f"{'throttle':<13}{'m/s':>7}{'m':>8}{'':>9}{'m/s^2':>8}{'m/s^2':>11}{'deg':>10}")
    for turn in measured.turns:
        print(
            f"{turn.throttle:<13.2f}{turn.speed:>7.3f}{turn.radius:>8.3f}"
            f"{turn.radius / kinematic:>9.2f}{turn.lateral:>8.3f}{turn.peak_lateral:>11.3f}"
            f"{math.degrees(turn.max_tilt):>10.1f}"
        )

    rows = {sim.control_period: measured}
    for period in args.periods:
        if period != sim.control_period:
            rows[period] = measure_car(SimConfig(control_period=period, nthread=args.nthread))
    print(f"\n{'period s':<10}" + "".join(f"{f.name:>17}" for f in dataclasses.fields(CarLimits)))
    for period in sorted(rows):
        limits = rows[period].limits
        print(
            f"{period:<10.2f}"
            + "".join(f"{getattr(limits, f.name):>17.3f}" for f in dataclasses.fields(CarLimits))
        )
    print(
        json.dumps(
            {
                "cpu": cpu_name(),
                "seconds": round(seconds, 3),
                "limits": {str(p): dataclasses.asdict(m.limits) for p, m in sorted(rows.items())},
                "defaults": dataclasses.asdict(defaults),
                "turns": [dataclasses.asdict(t) for t in measured.turns],
            }
        )
    )


if __name__ == "__main__":
    main()
