"""Dry-run estimates that hold: time and disk from the camera's own shots and the profile.

A dry run moves nothing and writes nothing to the session, but it asks the camera what
its shots cost:

- **Sizes** are what the camera reports for the files of a shot (ObjectInfo
  ObjectCompressedSize, ISO 15740 5.5.2), in the session's image format; a metered
  plan averages the sizes of its test shots (a JPEG's size follows its content).
- **Timings** are measured on one test shot made the way the runner makes a frame
  (set time, f-number and ISO; trigger; download every file to disk, fsynced and
  hashed; delete it from the card), on the wall clock: the camera's processing, its
  card write, the link and the host's own overhead are all in it. A plan that meters
  (``--bracket auto``, or EV steps without ``--base``) is metered here, where the rig
  is now, with the runner's own metering code; its test shots are timed too, and the
  bracket found here is assumed at every metered position.
- **Motion** comes from the rig profile (trapezoid moves at its speeds and
  accelerations, plus its settle time), timed from where the controller says the rig
  is, plus the first status poll after each move (a quarter of the profile's poll
  interval, :meth:`drivers.motion.grbl.GrblController._settle`); a rig that must home
  first adds a homing cycle estimated from the controller's ``$24..$27`` and ``$13x``
  settings the way GRBL runs it (limits.c ``limits_go_home``: seek at ``$25`` to the
  switch, pull off ``$27``, locate at ``$24``, pull off again, ``$26`` ms debounce after
  each phase), from the middle of the travel (where an unknown position is on average;
  the worst case, from the far end, is stated too).
- The runner's one overlap is modelled: the last download of a position runs during
  the move to the next position.

Simulated devices run on a scaled clock (``--time-scale``): device seconds are scaled
the same way, so the estimate is of the wall time the run will take.
"""

from __future__ import annotations

import contextlib
import math
import statistics
import tempfile
from collections.abc import Callable, Mapping
from fractions import Fraction
from pathlib import Path
from typing import Any

from rig.errors import RigError
from rig.exposure import NoiseModel, check_ev_span, plan_bracket
from rig.metering import ShotTiming, meter_scene, metering_shot
from rig.plans import Auto, EVs, Exposure, Meter, Metered, Plan, PlanSummary, ShotCost, summarize


def clock_scale(camera: Any) -> float:
    """Wall seconds per device second of the camera (1 for real hardware)."""
    scale = getattr(camera, "clock_scale", 1.0)
    return float(scale) if scale is not None else 1.0


def measure_shot(camera: Any, exposure: Exposure, workdir: Path) -> ShotTiming:
    """Time one shot made as the runner makes a frame, then delete it from the card.

    The exposure is applied twice, first as given and then with the f-number and ISO
    the camera reports (the runner sets all three on every frame after the first);
    the second application is the one timed.
    """
    applied = camera.apply(exposure)
    timings: list[ShotTiming] = []
    with contextlib.suppress(RigError):  # a body that gives no JPEG still downloaded
        metering_shot(camera, applied, download_to=workdir, timings=timings)
    if not timings or timings[0].download_s is None:
        raise RigError(f"{camera.label}: the test shot for the estimate failed")
    for f in workdir.iterdir():
        with contextlib.suppress(OSError):
            f.unlink()
    return timings[0]


def shot_cost(
    shots: list[ShotTiming],
    *,
    scale: float,
    link_bytes_per_s: float,
    poll_interval: float = 0.0,
    source: str = "a test shot",
) -> ShotCost:
    """Per-shot costs from timed test shots, in the order they were taken.

    The first shot of a process pays once for what later shots find ready (a camera
    waking up, a simulated one building its scene): the typical shot is the median of
    the later ones, and the first one's excess is counted once.
    """

    def beyond_exposure(s: ShotTiming, seconds: float) -> float:
        return max(0.0, seconds - scale * float(s.exposure_time))

    sizes = [s.bytes for s in shots if s.bytes > 0]
    per_shot = int(statistics.mean(sizes)) if sizes else 0
    overhead = [beyond_exposure(s, s.apply_s + s.trigger_s) for s in shots]
    usual = statistics.median(overhead[1:] if len(overhead) > 1 else overhead) if shots else 0.0
    first_extra = max(0.0, overhead[0] - usual) if len(overhead) > 1 else 0.0
    tests = [beyond_exposure(s, s.total_s) for s in shots[1:] if s.download_s is None]
    full = [s for s in shots if s.download_s is not None]
    if len(full) > 1 and full[0] is shots[0]:
        full = full[1:]  # the cold first shot's download is not the typical one
    download_s = None
    if full:
        bytes_full = sum(s.bytes for s in full)
        seconds = sum(s.download_s or 0.0 for s in full)
        download_s = seconds * per_shot / bytes_full if bytes_full else seconds / len(full)
    return ShotCost(
        bytes_per_shot=per_shot,
        link_bytes_per_s=link_bytes_per_s,
        overhead_s=usual,
        download_s=download_s,
        test_shot_s=statistics.median(tests) if tests else usual,
        clock_scale=scale,
        move_overhead_s=0.25 * poll_interval * scale,
        first_shot_extra_s=first_extra,
        source=source,
    )


def homing_seconds(rig: Any) -> tuple[float, float]:
    """Device seconds of the homing cycle the run will make first: (expected, worst).

    (0, 0) when the rig will not home (no switches, not required, or its position is
    known). See the module docstring for the model.
    """
    profile = getattr(rig, "profile", None)
    motion = getattr(rig, "motion", None)
    if profile is None or motion is None:
        return 0.0, 0.0
    controller = getattr(motion, "controller", None)
    if not (
        profile.homing_required
        and profile.homing_enabled
        and getattr(controller, "position_lost", False)
    ):
        return 0.0, 0.0
    info = getattr(motion, "info", None)
    settings: Mapping[int, float] = dict(getattr(info, "settings", {}) or {})
    seek = float(settings.get(25, 500.0)) / 60.0  # mm/s
    feed = float(settings.get(24, 25.0)) / 60.0
    debounce = float(settings.get(26, 250.0)) / 1000.0
    pull = float(settings.get(27, profile.pull_off or 1.0))
    travel = 0.0
    accel = math.inf
    for axis in profile.axes.values():
        spec = motion.axes.get(axis.name) if hasattr(motion, "axes") else None
        letter = getattr(spec, "letter", None)
        index = "XYZ".index(letter) if letter in ("X", "Y", "Z") else None
        span = (
            float(settings.get(130 + index, axis.maximum - axis.minimum))
            if index is not None
            else (axis.maximum - axis.minimum)
        )
        travel = max(travel, span)
        if axis.acceleration:
            accel = min(accel, float(axis.acceleration))

    def move(distance: float, rate: float) -> float:
        ramp = rate / accel if math.isfinite(accel) and accel > 0 else 0.0
        return distance / rate + ramp if rate > 0 else 0.0

    phases = move(pull, seek) + move(pull, feed) + move(pull, seek) + 4 * debounce
    return move(travel / 2, seek) + phases, move(travel, seek) + phases


def homed_position(rig: Any) -> dict[str, float]:
    """Where homing leaves each homed axis: ``$27`` off its switch, in logical units."""
    profile = getattr(rig, "profile", None)
    if profile is None:
        return {}
    pull = float(profile.pull_off or 0.0)
    out = {}
    for axis in profile.axes.values():
        if axis.home == "min":
            out[axis.name] = float(axis.minimum) + pull
        elif axis.home == "max":
            out[axis.name] = float(axis.maximum) - pull
    return out


def dry_run_meter(
    camera: Any, timings: list[ShotTiming], *, noise: NoiseModel | None = None
) -> Callable[[Meter], Metered]:
    """A ``meter`` for :func:`rig.plans.summarize`: meter here, as the run will there."""
    from rig.plans import resolve_static
    from rig.runner import _metering, camera_exposure_range, metered_base

    rng = camera_exposure_range(camera)
    noise = noise or NoiseModel()

    def meter(step: Meter) -> Metered:
        if isinstance(step.policy, EVs):
            check_ev_span(step.policy.steps, rng)  # before any test shot

        def shoot(t: Fraction) -> Any:
            return metering_shot(camera, Exposure(t, step.f_number, step.iso), timings=timings)

        with _metering(camera):
            metering, shots = meter_scene(shoot, list(rng.allowed))
        tests = [s.exposure_time for s in shots]
        if isinstance(step.policy, Auto):
            choice = plan_bracket(
                metering,
                rng.allowed,
                noise=noise,
                target_snr=step.policy.target_snr,
                max_shots=step.policy.max_shots,
            )
            exposures = [Exposure(t, step.f_number, step.iso) for t in choice.times]
            return Metered(exposures, tests, [], choice.reason)
        if isinstance(step.policy, EVs):
            base, notes = metered_base(metering, rng)
            static = resolve_static(step, rng, base=base)
            assert static is not None
            return Metered(static[0], tests, [*notes, *static[1]], f"around {base}")
        raise RigError(f"cannot meter for the bracket policy {step.policy!r}")

    return meter


def estimate(
    plan_factory: Callable[[], Plan],
    camera: Any,
    rig: Any = None,
    *,
    test_shot: bool = True,
) -> PlanSummary:
    """The dry run of a plan on these devices: snapped times, time and disk.

    Parameters
    ----------
    plan_factory : callable
        Returns a fresh plan generator (the plan is walked more than once).
    camera, rig :
        The session's devices (the rig may be None).
    test_shot : bool
        Measure the camera (test shots, deleted from the card). Without it the figures
        fall back to the camera's defaults (bytes per shot, link speed) and no
        metering is done: the worst-case bracket is assumed for metered positions.
    """
    from rig.runner import camera_exposure_range

    rng = camera_exposure_range(camera)
    scale = clock_scale(camera)
    link = float(getattr(camera, "link_bytes_per_s", 35e6))
    poll = float(getattr(getattr(rig, "profile", None), "poll_interval", 0.0) or 0.0)
    start: dict[str, float] = {}
    if rig is not None:
        with contextlib.suppress(RigError, AttributeError):
            start = dict(rig.position())
    homing = homing_seconds(rig) if rig is not None else (0.0, 0.0)
    homing_s, homing_max_s = homing[0] * scale, homing[1] * scale
    if homing_s:
        start.update(homed_position(rig))  # the first move starts where homing ends
    move_seconds = rig.estimate_seconds if rig is not None else None
    if not test_shot:
        worst = [Exposure(t) for t in rng.allowed[:: max(1, len(rng.allowed) // 7)]][:7]
        cost = ShotCost(
            bytes_per_shot=int(getattr(camera, "shot_bytes", 35_000_000)),
            link_bytes_per_s=link,
            clock_scale=scale,
            move_overhead_s=0.25 * poll * scale,
        )

        def assumed(step: Meter) -> Metered:
            # only the count of an EV bracket is known before it is metered there
            if isinstance(step.policy, EVs):
                check_ev_span(step.policy.steps, rng)
                n = min(len(step.policy.steps), len(rng.allowed))
                k = max(0, len(rng.allowed) // 2 - n // 2)
                return Metered([Exposure(t) for t in rng.allowed[k : k + n]])
            return Metered(worst)

        return summarize(
            plan_factory(),
            meter=assumed,
            move_seconds=move_seconds,
            exposure_range=rng,
            cost=cost,
            start=start,
            homing_s=homing_s,
            homing_max_s=homing_max_s,
        )
    timings: list[ShotTiming] = []
    found: dict[Any, Metered] = {}
    metering = dry_run_meter(camera, timings)

    def meter(step: Meter) -> Metered:  # meter once; both walks see the same brackets
        key = (step.policy, step.f_number, step.iso)
        if key not in found:
            found[key] = metering(step)
        return found[key]

    first = summarize(plan_factory(), meter=meter, exposure_range=rng)
    # the timed shot: the plan's shortest time, so the measurement itself is quick
    times = [s.exposure.exposure_time for s in first.shots] or [rng.allowed[len(rng.allowed) // 2]]
    with tempfile.TemporaryDirectory(prefix="hdrig-estimate-") as tmp:
        if not timings:  # nothing shot yet: a first shot wakes the camera (timed apart)
            timings.append(measure_shot(camera, Exposure(min(times)), Path(tmp)))
        timings.append(measure_shot(camera, Exposure(min(times)), Path(tmp)))
    cost = shot_cost(timings, scale=scale, link_bytes_per_s=link, poll_interval=poll)
    return summarize(
        plan_factory(),
        meter=meter,
        move_seconds=move_seconds,
        exposure_range=rng,
        cost=cost,
        start=start,
        homing_s=homing_s,
        homing_max_s=homing_max_s,
    )
