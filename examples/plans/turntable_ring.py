"""A light-field ring: ``n`` views evenly spaced around the turntable, one exposure set.

For view interpolation and refocusing every view must be exposed alike, so the scene is
metered once, at the first view, and that bracket is reused at every other view (a
``Meter`` step sends its bracket back into the plan; the runner journals it, so a
resumed run reuses exactly the same exposures). With ``single=True`` only the middle
exposure of the metered bracket is shot at each view: a ring of plain photographs.

Run it from the command line, from any directory::

    rig capture plan examples/plans/turntable_ring.py:plan ring --param views=8 \
        --param single=true --camera sim: --motion sim://grbl \
        --profile examples/profiles/turntable.toml

or with the Python API::

    from rig.devices import connect
    from rig.session import start

    with connect("sim:", "sim://grbl", "examples/profiles/turntable.toml") as (cam, rig):
        start("ring", {"name": "python", "ref": "examples/plans/turntable_ring.py:plan",
                       "kwargs": {"views": 8, "single": True}}, cam, rig)
"""

from __future__ import annotations

from rig.errors import ConfigError
from rig.plans import Auto, Expose, Meter, Move, Plan, Settle, position_for_azimuth


def plan(
    views: int = 8,
    start_deg: float = 0.0,
    span_deg: float = 360.0,
    target_snr: float = 10.0,
    single: bool = False,
) -> Plan:
    """Meter at the first view, then shoot the same exposures at every view.

    Parameters
    ----------
    views : int
        Number of views (>= 1).
    start_deg, span_deg : float
        First azimuth and the angle the ring covers, degrees; a full circle leaves out
        the view at ``start + 360`` (the same as the first).
    target_snr : float
        Shadow SNR the metered bracket must reach.
    single : bool
        Shoot only the middle exposure of the bracket at each view.
    """
    # checked here, outside the generator, so a bad argument fails when the plan is
    # built (before the session directory is made), not at the first step
    if int(views) != views or views < 1:
        raise ConfigError(f"a ring needs a whole number of views >= 1, got {views}")
    closed = abs(span_deg) >= 360.0
    step = span_deg / (views if closed else max(1, views - 1))
    azimuths = [start_deg + i * step for i in range(int(views))]
    return _ring(azimuths, target_snr, single)


def _ring(azimuths: list[float], target_snr: float, single: bool) -> Plan:
    exposures = None
    for az in azimuths:
        pos = position_for_azimuth(az)
        yield Move(pos, {"azimuth": az})
        yield Settle(pos)
        if exposures is None:
            bracket = yield Meter(pos, Auto(target_snr=target_snr))
            exposures = [bracket[len(bracket) // 2]] if single else list(bracket)
        for k, exposure in enumerate(exposures):
            yield Expose(pos, k, exposure)
