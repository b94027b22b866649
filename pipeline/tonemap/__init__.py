"""Tone mapping: HDR radiance to display images.

Every operator takes a scene-linear ``H x W[x C]`` image (NaN, Inf, negative and hot
pixels handled by the policy in :mod:`pipeline.tonemap.common`) and returns float32
``H x W x 3`` in [0, 1], display-referred and sRGB-encoded; :func:`to_srgb8` turns it into
8-bit codes. Pick one by name::

    from pipeline.tonemap import tonemap, to_srgb8
    png = to_srgb8(tonemap(hdr, method="durand", target_contrast=8))

======================  =====================================================
name                    operator (module)
======================  =====================================================
``linear``              exposure, clip, gamma (``linear``)
``log``                 global logarithmic curve (``logarithmic``)
``sqrt``                global square-root curve (``square_root``)
``photoreceptor``       Naka-Rushton S-curve, Reinhard & Devlin 2005
``reinhard-global``     photographic, global, Reinhard et al. 2002
``reinhard-local``      photographic, dodging and burning, Reinhard et al. 2002
``durand``              bilateral base/detail, Durand & Dorsey 2002
``retinex``             multiscale retinex, Rahman, Jobson & Woodell 1996
``retinex-pyramid``     the same on a blur pyramid, fixed gain/offset (``pyramid``)
``mertens``             exposure fusion of a virtual bracket, Mertens et al. 2007
``bloom``               glare above a threshold, then another operator
======================  =====================================================

Exposure fusion of a real LDR bracket is :func:`exposure_fusion` (it takes frames, not
radiance). Quality is scored by :func:`pipeline.tonemap.quality.tmqi`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np

from pipeline.tonemap.bloom import add_bloom, tonemap_bloom
from pipeline.tonemap.common import (
    TonemapInputError,
    TonemapParameterError,
    invalid_pixels,
    sanitize,
    srgb_decode,
    srgb_encode,
    to_srgb8,
)
from pipeline.tonemap.durand2002 import tonemap_durand
from pipeline.tonemap.linear import tonemap_linear
from pipeline.tonemap.logarithmic import tonemap_log
from pipeline.tonemap.mertens2007 import fuse as exposure_fusion
from pipeline.tonemap.mertens2007 import tonemap_mertens, virtual_bracket
from pipeline.tonemap.pyramid import add_pyramid_bloom, tonemap_retinex_pyramid
from pipeline.tonemap.rahman1996 import tonemap_retinex
from pipeline.tonemap.reinhard2002 import tonemap_reinhard_global, tonemap_reinhard_local
from pipeline.tonemap.reinhard_devlin2005 import tonemap_photoreceptor
from pipeline.tonemap.square_root import tonemap_sqrt

Operator = Callable[..., np.ndarray]

#: Operator name -> function ``f(image, **params) -> display image``.
METHODS: dict[str, Operator] = {
    "linear": tonemap_linear,
    "log": tonemap_log,
    "sqrt": tonemap_sqrt,
    "photoreceptor": tonemap_photoreceptor,
    "reinhard-global": tonemap_reinhard_global,
    "reinhard-local": tonemap_reinhard_local,
    "durand": tonemap_durand,
    "retinex": tonemap_retinex,
    "retinex-pyramid": tonemap_retinex_pyramid,
    "mertens": tonemap_mertens,
    "bloom": tonemap_bloom,
}

#: Operators that promise a monotone map of luminance (for grey input: of every channel).
MONOTONE = frozenset({"linear", "log", "sqrt", "photoreceptor", "reinhard-global"})


def operator_parameters(method: str) -> dict[str, Any]:
    """The keyword parameters of operator ``method`` and their defaults."""
    func = _operator(method)
    return {
        name: p.default
        for name, p in inspect.signature(func).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    }


def _operator(method: str) -> Operator:
    try:
        return METHODS[method]
    except (KeyError, TypeError):
        raise TonemapParameterError(
            f"unknown tone-mapping operator {method!r}; choose from {', '.join(METHODS)}"
        ) from None


def tonemap(image: np.ndarray, method: str = "reinhard-global", **params: Any) -> np.ndarray:
    """Tone-map ``image`` with operator ``method`` (a name in :data:`METHODS`).

    Parameters
    ----------
    image : ndarray, (H, W), (H, W, 1), (H, W, 3) or (H, W, 4)
        Scene-linear radiance.
    method : str
        Operator name.
    **params
        The operator's keyword parameters (see :func:`operator_parameters`).

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1], sRGB-encoded.

    Raises
    ------
    TonemapParameterError
        Unknown operator, unknown parameter or a parameter out of range.
    TonemapInputError
        The array is not an image.
    """
    func = _operator(method)
    known = operator_parameters(method)
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise TonemapParameterError(
            f"operator {method!r} has no parameter {', '.join(unknown)}; "
            f"it takes {', '.join(known) or 'none'}"
        )
    return func(image, **params)


__all__ = [
    "METHODS",
    "MONOTONE",
    "TonemapInputError",
    "TonemapParameterError",
    "add_bloom",
    "add_pyramid_bloom",
    "exposure_fusion",
    "invalid_pixels",
    "operator_parameters",
    "sanitize",
    "srgb_decode",
    "srgb_encode",
    "to_srgb8",
    "tonemap",
    "virtual_bracket",
]
