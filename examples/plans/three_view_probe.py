"""A light probe seen from three sides: views at azimuth 0, 120 and 240 degrees.

Two views of a mirror ball (the default ``probe`` plan shoots 0 and 90) leave the
ball's rim, where the reflection is most stretched, covered once; three views 120
degrees apart see every direction near the centre of at least one ball image. Each
view meters its own bracket (``Auto``), because the sun is in some views and not in
others.

Run it from the command line, from any directory (``--param`` takes the function's
arguments; ``rig resume`` later runs the copy of this file the session keeps)::

    rig capture plan examples/plans/three_view_probe.py:plan probe3 \
        --camera sim: --motion sim://grbl --profile examples/profiles/turntable.toml \
        --param times=1/500,1/60

or with the Python API (see examples/scripted_probe.py)::

    from rig.devices import connect
    from rig.session import start

    with connect("sim:", "sim://grbl", "examples/profiles/turntable.toml") as (cam, rig):
        start("probe3", {"name": "python", "ref": "examples/plans/three_view_probe.py:plan",
                         "kwargs": {"target_snr": 10}}, cam, rig)
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

from rig.plans import Auto, Expose, Meter, Move, Plan, Settle, Times, position_for_azimuth


def plan(
    azimuths: Sequence[float] = (0.0, 120.0, 240.0),
    target_snr: float = 10.0,
    max_shots: int = 9,
    times: Sequence[str] | None = None,
) -> Plan:
    """Move to each azimuth, settle, meter (or take ``times``), shoot the bracket.

    Parameters
    ----------
    azimuths : sequence of float
        Views, degrees (the rig profile's soft limits apply).
    target_snr : float
        Shadow SNR the metered bracket must reach (Hasinoff et al. 2010).
    max_shots : int
        Cap on each metered bracket.
    times : sequence of str, optional
        Fixed exposure times (``"1/250"``) instead of metering.
    """
    policy = (
        Times(tuple(Fraction(t) for t in times))
        if times
        else Auto(target_snr=target_snr, max_shots=max_shots)
    )
    for az in azimuths:
        pos = position_for_azimuth(float(az))
        yield Move(pos, {"azimuth": float(az)})
        yield Settle(pos)
        exposures = yield Meter(pos, policy)
        for k, exposure in enumerate(exposures):
            yield Expose(pos, k, exposure)
