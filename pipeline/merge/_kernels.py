"""Fused numba kernels of the merge: one pass over every frame per pixel.

The merge of :mod:`pipeline.merge.engine` (Debevec & Malik 1997 eq. 6 in the linear
domain; Granados et al. 2010 eq. 3 with w = 1 / var),

    X = sum_j w_j X_j / sum_j w_j,     var(X) = sum_j w_j^2 var_j / (sum_j w_j)^2,

evaluated from per-frame look-up tables of (w X, w[, w^2 var]) over code values z in one
pass: each input byte is read once, the sums of a sample stay in registers while the
loop over frames (unrolled: the frame count is a compile-time constant) visits every
frame, radiance, variance and flags are written once. Sums run over the frames in
input order in float32 from the same float32 tables as numpy's ``np.take`` path, so
they agree to float32 rounding with the general numpy path (which forms w X from w and
X per sample). Pixels with no valid sample in a channel are not
resolved here: they get :data:`EMPTY_BIT` ``<< c`` in ``flags`` and the caller applies
the policies of :func:`pipeline.merge.engine._fill_empty` to those few pixels only.

:func:`demosaic_padded` is Malvar, He & Cutler (ICASSP 2004, Fig. 2) evaluated only
for the two colours missing at each site, on a mosaic padded by two pixels.

Compiled code is cached on disk (``cache=True``) next to this module or, when that is
not writable, in numba's user cache directory; with neither usable the kernels compile
in each process (:data:`CACHED` False). No warning is raised in any case. Loading the
cached code costs about 0.4 s once per process (numba's runtime start-up).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline import _jit

#: Flags bit of "channel 0 has no valid sample"; channel c uses ``EMPTY_BIT << c``.
EMPTY_BIT = 16

_compiled = _jit.compiled


@nb.njit(inline="always")
def _clean(o, v):  # pragma: no cover - compiled
    """(X, variance) as written: non-finite X and bad variances become 0."""
    if not np.isfinite(o):
        o = np.float32(0.0)
    if not (np.isfinite(v) and v >= 0):
        v = np.float32(0.0)
    return o, v


@nb.njit(inline="always")
def _store(out, var, y, x, c, n, d, q, tiny, hat):  # noqa: PLR0917  # pragma: no cover
    """Write X = n / d and its variance; returns the empty-channel bit (0 or 1)."""
    o, v = _clean(n / max(d, tiny),
                  q / max(d * d, tiny) if hat else np.float32(1.0) / max(d, tiny))  # fmt: skip
    out[y, x, c] = o
    var[y, x, c] = v
    return 1 if d <= 0 else 0


@_compiled
def merge_lut(frames, wl, ql, out, var, flags, tiny):  # noqa: PLR0917  # pragma: no cover
    """Merge (h, W, C) integer frames through per-frame look-up tables.

    ``frames`` is a tuple of (h, W, C) arrays of one integer dtype (the tuple length
    is a compile-time constant, so the loop over frames unrolls). ``wl`` (J, C, K)
    complex64 packs (w X, w) as (real, imaginary), so one 8-byte load and one
    two-lane add serve both sums (complex addition adds the parts separately, so the
    rounding is that of two float32 sums). ``ql`` (J, C, K) float32 holds w^2 var
    for hat weights (var = sum w^2 var / (sum w)^2); with shape (J, C, 0) the
    variance is 1 / sum w (noise weights). Writes ``out``/``var`` (h, W, C) float32
    and ``flags`` (h, W) uint8 (0, or EMPTY_BIT << c bits). Non-finite results
    (float32 overflow) become 0, as numpy's ``nan_to_num`` would make them, and
    variances are clamped at 0. Returns the number of flagged pixels.
    """
    J = len(frames)
    h, W, C = out.shape
    hat = ql.shape[2] > 0
    counts = np.zeros(h, np.int64)
    for y in nb.prange(h):
        n_flag = 0
        for x in range(W):
            f = 0
            for c in range(C):
                a = np.complex64(0.0)
                q = np.float32(0.0)
                if hat:
                    for j in range(J):
                        z = frames[j][y, x, c]
                        a += wl[j, c, z]
                        q += ql[j, c, z]
                else:
                    for j in range(J):
                        a += wl[j, c, frames[j][y, x, c]]
                f |= _store(out, var, y, x, c, a.real, a.imag, q, tiny, hat) << c
            flags[y, x] = np.uint8(f * EMPTY_BIT)
            n_flag += f != 0
        counts[y] = n_flag
    return counts.sum()


@nb.njit(inline="always")
def _store3(orow, vrow, x, n0, n1, n2, d0, d1, d2, tiny):  # noqa: PLR0917  # pragma: no cover
    """:func:`_store` of noise weights for three channels (var = 1 / sum w)."""
    orow[x, 0], vrow[x, 0] = _clean(n0 / max(d0, tiny), np.float32(1.0) / max(d0, tiny))
    orow[x, 1], vrow[x, 1] = _clean(n1 / max(d1, tiny), np.float32(1.0) / max(d1, tiny))
    orow[x, 2], vrow[x, 2] = _clean(n2 / max(d2, tiny), np.float32(1.0) / max(d2, tiny))
    return (d0 <= 0) | ((d1 <= 0) << 1) | ((d2 <= 0) << 2)


@_compiled
def merge_lut_rgb(frames, wl, ql, out, var, flags, tiny):  # noqa: PLR0917  # pragma: no cover
    """:func:`merge_lut` for three channels, bit for bit, about 1.3x faster.

    The three channels' sums are separate variables (no loop over channels), so the
    frames' loads and the three two-lane adds of a pixel issue together; rows are
    addressed once. Hat weights (``ql`` not empty) go through :func:`_store`.
    """
    J = len(frames)
    h, W, _ = out.shape
    hat = ql.shape[2] > 0
    t0 = wl[:, 0, :]
    t1 = wl[:, 1, :]
    t2 = wl[:, 2, :]
    counts = np.zeros(h, np.int64)
    for y in nb.prange(h):
        n_flag = 0
        orow = out[y]
        vrow = var[y]
        for x in range(W):
            a0 = np.complex64(0.0)
            a1 = np.complex64(0.0)
            a2 = np.complex64(0.0)
            for j in range(J):
                px = frames[j][y, x]
                a0 += t0[j, px[0]]
                a1 += t1[j, px[1]]
                a2 += t2[j, px[2]]
            if hat:
                f = 0
                for c in range(3):
                    a = a0 if c == 0 else (a1 if c == 1 else a2)
                    q = np.float32(0.0)
                    for j in range(J):
                        q += ql[j, c, frames[j][y, x, c]]
                    f |= _store(out, var, y, x, c, a.real, a.imag, q, tiny, True) << c
            else:
                f = _store3(orow, vrow, x, a0.real, a1.real, a2.real, a0.imag, a1.imag,
                            a2.imag, tiny)  # fmt: skip
            flags[y, x] = np.uint8(f * EMPTY_BIT)
            n_flag += f != 0
        counts[y] = n_flag
    return counts.sum()


@nb.njit(inline="always")
def _store_sums(orow, vrow, x, c, n, q, d, tiny):  # noqa: PLR0917  # pragma: no cover
    """Write X = n / d and var = q / d^2 (cleaned); returns the empty-channel bit."""
    orow[x, c], vrow[x, c] = _clean(n / max(d, tiny), q / max(d * d, tiny))
    return 1 if d <= 0 else 0


@_compiled
def merge_lut_shared(frames, tab, out, var, flags, tiny):  # noqa: PLR0917  # pragma: no cover
    """Merge (h, W, 3) frames with one weight per frame and pixel for all channels.

    ``tab`` (J, 3, K, 4) float32 holds each frame's (X, w, var, -) per channel and code.
    Frame j's weight at a pixel is the smallest of its channels' weights, so a frame
    clipped or dark in any channel gives nothing there, and the channels of a pixel
    come from the same frames in the same proportions (a colour is not mixed from
    different exposures, channel by channel; OpenCV's MergeDebevec shares one weight
    too, the mean over channels). X_c = sum w X_c / sum w, var_c = sum w^2 var_c /
    (sum w)^2. Where no frame is valid in every channel, each channel falls back to its
    own weights (a saturated colour); a channel still empty gets ``EMPTY_BIT << c``.
    Returns the number of flagged pixels.
    """
    J = len(frames)
    h, W, _ = out.shape
    zero = np.float32(0.0)
    t0 = tab[:, 0]
    t1 = tab[:, 1]
    t2 = tab[:, 2]
    counts = np.zeros(h, np.int64)
    for y in nb.prange(h):
        n_flag = 0
        orow = out[y]
        vrow = var[y]
        for x in range(W):
            d = zero
            n0 = n1 = n2 = q0 = q1 = q2 = zero
            for j in range(J):
                px = frames[j][y, x]
                a, b, c = px[0], px[1], px[2]
                # branch-free: a frame with a weightless channel adds w = 0 (its values
                # are finite), so the sums are those over the frames valid in all three
                w = min(t0[j, a, 1], t1[j, b, 1], t2[j, c, 1])
                ww = w * w
                d += w
                n0 += w * t0[j, a, 0]
                n1 += w * t1[j, b, 0]
                n2 += w * t2[j, c, 0]
                q0 += ww * t0[j, a, 2]
                q1 += ww * t1[j, b, 2]
                q2 += ww * t2[j, c, 2]
            if d > 0:
                _store_sums(orow, vrow, x, 0, n0, q0, d, tiny)
                _store_sums(orow, vrow, x, 1, n1, q1, d, tiny)
                _store_sums(orow, vrow, x, 2, n2, q2, d, tiny)
                flags[y, x] = np.uint8(0)
                continue
            f = 0
            for ch in range(3):
                dc = zero
                nc = zero
                qc = zero
                for j in range(J):
                    z = frames[j][y, x, ch]
                    w = tab[j, ch, z, 1]
                    dc += w
                    nc += w * tab[j, ch, z, 0]
                    qc += w * w * tab[j, ch, z, 2]
                f |= _store_sums(orow, vrow, x, ch, nc, qc, dc, tiny) << ch
            flags[y, x] = np.uint8(f * EMPTY_BIT)
            n_flag += f != 0
        counts[y] = n_flag
    return counts.sum()


@_compiled
def merge_lut_mosaic(mosaics, wl, ql, out, var, flags, tiny):  # noqa: PLR0917  # pragma: no cover
    """:func:`merge_lut` for 2x2 CFA mosaics (2h, 2w) read as four site planes.

    Site s = 2 sy + sx of plane pixel (y, x) is mosaic pixel (2y + sy, 2x + sx), the
    channel order of :class:`pipeline.merge.sources.MosaicSource`; ``out`` is (h, w, 4).
    """
    J = len(mosaics)
    h, W, _ = out.shape
    hat = ql.shape[2] > 0
    counts = np.zeros(h, np.int64)
    for y in nb.prange(h):
        n_flag = 0
        for x in range(W):
            f = 0
            for s in range(4):
                yy = 2 * y + (s >> 1)
                xx = 2 * x + (s & 1)
                a = np.complex64(0.0)
                q = np.float32(0.0)
                if hat:
                    for j in range(J):
                        z = mosaics[j][yy, xx]
                        a += wl[j, s, z]
                        q += ql[j, s, z]
                else:
                    for j in range(J):
                        a += wl[j, s, mosaics[j][yy, xx]]
                f |= _store(out, var, y, x, s, a.real, a.imag, q, tiny, hat) << s
            flags[y, x] = np.uint8(f * EMPTY_BIT)
            n_flag += f != 0
        counts[y] = n_flag
    return counts.sum()


@_compiled
def noise_ratios(frames, value, var, weight, ref, step, out):  # noqa: PLR0917  # pragma: no cover
    """Normalised disagreements with the reference on a ``step`` subgrid, per frame.

    ``out[j, (p * C) + c] = |X_j - X_r| / sqrt(var_j + var_r)`` at subgrid pixel p
    (row-major over ``[::step, ::step]``) where frame j and the reference are both
    valid in channel c, else +inf; float32 as numpy evaluates it. ``value``, ``var``,
    ``weight`` are (J, C, K) tables. Returns the count of valid samples per frame.
    """
    J = len(frames)
    H, W, C = frames[0].shape
    hs = (H + step - 1) // step
    ws = (W + step - 1) // step
    counts = np.zeros((hs, J), np.int64)
    inf = np.float32(np.inf)
    for yi in nb.prange(hs):
        y = yi * step
        for xi in range(ws):
            x = xi * step
            base = (yi * ws + xi) * C
            for c in range(C):
                zr = frames[ref][y, x, c]
                xr = value[ref, c, zr]
                vr = var[ref, c, zr]
                ok_r = weight[ref, c, zr] > 0
                for j in range(J):
                    if j == ref:
                        continue
                    z = frames[j][y, x, c]
                    if ok_r and weight[j, c, z] > 0:
                        out[j, base + c] = np.abs(value[j, c, z] - xr) / np.sqrt(var[j, c, z] + vr)
                        counts[yi, j] += 1
                    else:
                        out[j, base + c] = inf
    total = np.zeros(J, np.int64)
    for j in range(J):
        total[j] = counts[:, j].sum()
    return total


@_compiled
def grey_mean(chans, out):  # pragma: no cover - compiled
    """``out = (chans[0] + chans[1] + ...) / len(chans)`` of integer planes, in float32.

    The float32 sums run in channel order, as numpy's ``g += c`` loop forms them, so
    the grey image is bit for bit the numpy one. ``chans`` is a tuple of (h, w) views
    of one dtype (strided views are fine).
    """
    h, w = out.shape
    n = np.float32(len(chans))
    for y in nb.prange(h):
        for x in range(w):
            acc = np.float32(0.0)
            for c in range(len(chans)):
                acc += np.float32(chans[c][y, x])
            out[y, x] = acc / n


@_compiled
def mark_below(planes, flags, floor, bit):  # pragma: no cover - compiled
    """``flags |= bit`` where every channel of ``planes`` (h, w, C) is below ``floor``."""
    h, w, C = planes.shape
    for y in nb.prange(h):
        for x in range(w):
            below = True
            for c in range(C):
                below &= planes[y, x, c] < floor
            if below:
                flags[y, x] |= bit


@_compiled
def balance_to_mosaic(planes, cap, gain, padded):  # pragma: no cover - compiled
    """Site planes (h, w, 4) -> mosaic min(p, cap_s) * gain_s inside a 2-pixel border.

    ``padded`` is (2h + 4, 2w + 4) float32; only its interior is written (see
    :func:`reflect_border`).
    """
    h, w, _ = planes.shape
    for y in nb.prange(h):
        for sy in range(2):
            row = padded[2 + 2 * y + sy]
            for x in range(w):
                for sx in range(2):
                    s = 2 * sy + sx
                    row[2 + 2 * x + sx] = min(planes[y, x, s], cap[s]) * gain[s]


def reflect_border(padded: np.ndarray) -> None:
    """Fill the 2-pixel border of ``padded`` by reflection without the edge pixel.

    That is OpenCV's BORDER_REFLECT_101 (row -1 is row 1, row -2 is row 2), numpy's
    ``mode="reflect"``; tiny images (fewer than 3 rows or columns) go through numpy.
    """
    inner = padded[2:-2, 2:-2]
    if min(inner.shape) < 3:
        padded[:] = np.pad(inner.copy(), 2, mode="reflect")
        return
    padded[2:-2, 0] = padded[2:-2, 4]
    padded[2:-2, 1] = padded[2:-2, 3]
    padded[2:-2, -1] = padded[2:-2, -5]
    padded[2:-2, -2] = padded[2:-2, -4]
    padded[0] = padded[4]
    padded[1] = padded[3]
    padded[-1] = padded[-5]
    padded[-2] = padded[-4]


@_compiled
def demosaic_padded(m, colour, rgb, lo):  # pragma: no cover - compiled
    """Malvar-He-Cutler (2004, Fig. 2) demosaic of a mosaic padded by two pixels.

    ``m`` (H + 4, W + 4) float32, ``colour`` (4,) the colour (0 R, 1 G, 2 B) of site
    2 sy + sx, ``rgb`` (H, W, 3) float32 output, clamped below at ``lo`` (float32;
    -inf for none). At each pixel only the
    two missing colours are filtered (gains alpha = 1/2, beta = 5/8, gamma = 3/4; the
    filters are the paper's, in units of 1/8):

    * G at R/B: 4 C + 2 (N1 + S1 + W1 + E1) - (N2 + S2 + W2 + E2);
    * R/B at G, colour of the row: 5 C + 4 (W1 + E1) - (W2 + E2) - (4 diagonals)
      + (N2 + S2) / 2; colour of the column: the transpose;
    * B/R at R/B: 6 C + 2 (4 diagonals) - 3/2 (N2 + S2 + W2 + E2).

    Each result is then clamped to the range of the samples of its colour that bilinear
    interpolation would average (the 2 row or column neighbours, the 4 axial greens or
    the 4 diagonals): the Laplacian correction keeps its sharpening inside that range
    but cannot ring across an edge of 1e4:1 (a sun, a window), where unclamped Malvar
    overshoots by stops.
    """
    H, W, _ = rgb.shape
    eighth = np.float32(0.125)
    half = np.float32(0.5)
    for Y in nb.prange(H):
        py = Y + 2
        for X in range(W):
            px = X + 2
            s = 2 * (Y & 1) + (X & 1)
            here = colour[s]
            c0 = m[py, px]
            n1, s1, w1, e1 = m[py - 1, px], m[py + 1, px], m[py, px - 1], m[py, px + 1]
            n2, s2, w2, e2 = m[py - 2, px], m[py + 2, px], m[py, px - 2], m[py, px + 2]
            diag = m[py - 1, px - 1] + m[py - 1, px + 1] + m[py + 1, px - 1] + m[py + 1, px + 1]
            if here == 1:
                row_c = colour[2 * (Y & 1) + 1 - (X & 1)]
                a = (5 * c0 + 4 * (w1 + e1) - (w2 + e2) - diag + half * (n2 + s2)) * eighth
                b = (5 * c0 + 4 * (n1 + s1) - (n2 + s2) - diag + half * (w2 + e2)) * eighth
                # clamp to the samples bilinear would average: no over/undershoot rings
                a = min(max(a, min(w1, e1)), max(w1, e1))
                b = min(max(b, min(n1, s1)), max(n1, s1))
                rgb[Y, X, 1] = max(c0, lo)
                rgb[Y, X, row_c] = max(a, lo)
                rgb[Y, X, 2 - row_c] = max(b, lo)
            else:
                g = (4 * c0 + 2 * (n1 + s1 + w1 + e1) - (n2 + s2 + w2 + e2)) * eighth
                o = (6 * c0 + 2 * diag - np.float32(1.5) * (n2 + s2 + w2 + e2)) * eighth
                g = min(max(g, min(n1, s1, w1, e1)), max(n1, s1, w1, e1))
                d1, d2 = m[py - 1, px - 1], m[py - 1, px + 1]
                d3, d4 = m[py + 1, px - 1], m[py + 1, px + 1]
                o = min(max(o, min(d1, d2, d3, d4)), max(d1, d2, d3, d4))
                rgb[Y, X, here] = max(c0, lo)
                rgb[Y, X, 1] = max(g, lo)
                rgb[Y, X, 2 - here] = max(o, lo)


@_compiled
def expand_sites(var_planes, flags, colour, gain2, var_out, flags_out):  # noqa: PLR0917  # pragma: no cover
    """Per-pixel variance and flags of the demosaiced image from the site planes.

    Output channel c of every pixel of a 2x2 cell gets the mean over the cell's sites
    of colour c of ``gain2_s * var_s`` (white balance squared); flags repeat per cell.
    """
    h, w, _ = var_planes.shape
    for y in nb.prange(h):
        for x in range(w):
            acc0 = np.float32(0.0)
            acc1 = np.float32(0.0)
            acc2 = np.float32(0.0)
            n0 = 0
            n1 = 0
            n2 = 0
            for s in range(4):
                v = var_planes[y, x, s] * gain2[s]
                c = colour[s]
                if c == 0:
                    acc0 += v
                    n0 += 1
                elif c == 1:
                    acc1 += v
                    n1 += 1
                else:
                    acc2 += v
                    n2 += 1
            v0 = acc0 / np.float32(max(n0, 1))
            v1 = acc1 / np.float32(max(n1, 1))
            v2 = acc2 / np.float32(max(n2, 1))
            f = flags[y, x]
            for sy in range(2):
                for sx in range(2):
                    var_out[2 * y + sy, 2 * x + sx, 0] = v0
                    var_out[2 * y + sy, 2 * x + sx, 1] = v1
                    var_out[2 * y + sy, 2 * x + sx, 2] = v2
                    flags_out[2 * y + sy, 2 * x + sx] = f


@nb.njit(inline="always")
def _tol_test(ks, var, ref_var, rel, ref_v, floor, value):  # noqa: PLR0917  # pragma: no cover
    """(dev, tol) of one sample against the stand-in reference, as :func:`_consist_px`."""
    tol = ks * np.sqrt(var + ref_var)
    tol += rel * ref_v
    dev = np.abs(value - ref_v)
    tol = max(tol, floor)
    return dev, tol


@nb.njit(inline="always")
def _bound_bad(tab, j, c, z, lower, upper, bf, ks):  # noqa: PLR0917  # pragma: no cover
    """Frame j's channel c contradicts the reference's bounds (valid samples only)."""
    if tab[j, c, z, 1] > 0:
        value = tab[j, c, z, 0]
        k = ks * tab[j, c, z, 3]
        return (value < lower * bf - k) | (value > upper / bf + k)
    return False


@nb.njit(inline="always")
def _consist_px(codes, tab, ref_hl, upper_c, r, order, ksig, p, scratch):  # noqa: PLR0917  # pragma: no cover
    """Consistency test of one pixel over its frames' codes ``codes`` (J, C).

    ``r`` is the reference frame. ``scratch`` (C, 6) float32 receives lower, upper,
    ref_v, ref_var, num, den per channel. ``ksig`` (J,) float32 is k_sigma * scale_j;
    ``p`` float32 is (bound_factor, rel_tol, 1e-30, tiny, 1 if some frame has a
    negative valid value else 0, well_exposed): without a bound (lower 0, upper inf) a frame
    violates only where X_j < -k sigma_j, so the bound test is skipped when no frame
    can. Returns (count, excess, violation, any lower bound > 0).
    """
    J, C = codes.shape
    bf = p[0]
    rel = p[1]
    floor = p[2]
    any_lower = False
    bounded = False
    all_dark = True  # a dark bound holds only where every channel is dark
    for c in range(C):
        all_dark &= (ref_hl[c, codes[r, c]] & 2) != 0
    for c in range(C):
        z = codes[r, c]
        hl = ref_hl[c, z]
        lower = tab[r, c, z, 0] if hl & 1 else np.float32(0.0)
        scratch[c, 0] = lower
        scratch[c, 1] = upper_c[c] if all_dark else np.float32(np.inf)
        scratch[c, 4] = np.float32(0.0)
        scratch[c, 5] = np.float32(0.0)
        any_lower |= lower > 0
        bounded |= (hl & 1) != 0 or all_dark
    # Bound violations per frame (bit j), then the stand-in reference: the first frame
    # in time order well exposed in every channel (weight > 0 and at least well_exposed
    # times the best weight of a frame not contradicting the bounds) that does not
    # contradict the bounds.
    viol_bits = 0
    for j in range(J):
        if j == r or not (bounded or p[4] > 0):
            continue  # no bound here, and no frame has a negative valid value
        bad = False
        for c in range(C):
            bad |= _bound_bad(tab, j, c, codes[j, c], scratch[c, 0], scratch[c, 1], bf, ksig[j])
        if bad:
            viol_bits |= 1 << j
    # scratch[c, 4] holds the best weight of a frame not contradicting the bounds, times
    # well_exposed, until the sums below reuse it
    for c in range(C):
        best = np.float32(0.0)
        for j in range(J):
            if not (viol_bits >> j & 1):
                best = max(best, tab[j, c, codes[j, c], 1])
        scratch[c, 4] = best * p[5]
    have = False
    for i in range(J):
        j = order[i]
        if viol_bits >> j & 1:
            continue
        valid_all = True
        for c in range(C):
            w = tab[j, c, codes[j, c], 1]
            valid_all &= (w > 0) & (w >= scratch[c, 4])
        if valid_all:
            for c in range(C):
                z = codes[j, c]
                scratch[c, 2] = tab[j, c, z, 0]
                scratch[c, 3] = tab[j, c, z, 2]
            have = True
            break
    for c in range(C):
        scratch[c, 4] = np.float32(0.0)
    count = 0
    excess = np.float32(0.0)
    for j in range(J):
        viol = viol_bits >> j & 1 != 0
        ratio_bad = False
        valid = True
        for c in range(C):
            z = codes[j, c]
            value = tab[j, c, z, 0]
            weight = tab[j, c, z, 1]
            valid &= weight > 0
            if have:
                dev, tol = _tol_test(ksig[j], tab[j, c, z, 2], scratch[c, 3], rel, scratch[c, 2],
                                     floor, value)  # fmt: skip
                # fl(dev / tol) > 1 exactly when dev > tol (tol > 0); ratios <= 1 never
                # reach ``excess`` (it is kept only where a valid frame has one > 1).
                if dev > tol:
                    ratio_bad = True
                    if weight > 0:
                        excess = max(excess, dev / tol)
        bad = ratio_bad and valid and have
        count += bad
        if not (bad or viol):
            for c in range(C):
                z = codes[j, c]
                w = tab[j, c, z, 1]
                scratch[c, 4] += w * tab[j, c, z, 0]
                scratch[c, 5] += w
    return count, excess, viol_bits != 0, any_lower


@nb.njit(inline="always")
def _consist_store(cons, y, x, scratch, out, violation, any_lower, tiny):  # noqa: PLR0917  # pragma: no cover
    """Consistent value per channel: the kept frames' merge, else ``out`` (or the bound)."""
    C = scratch.shape[0]
    none_any = False
    for c in range(C):
        none_any |= scratch[c, 5] <= 0
    bound_only = none_any and violation and any_lower
    for c in range(C):
        den = scratch[c, 5]
        if den <= 0:
            o = out[y, x, c]
            lower = scratch[c, 0]
            if bound_only and lower > 0:
                o = max(o, lower)
            cons[y, x, c] = o
        else:
            cons[y, x, c] = scratch[c, 4] / max(den, tiny)
    return bound_only


@_compiled
def consistency_lut(  # noqa: PLR0917  # pragma: no cover
    frames, tab, ref_hl, upper, ref, order, ksig, p, out, cons, count, excess, viol, bound
):
    """:func:`pipeline.deghost.consistency.consistency_test` fused, for (h, W, C) codes.

    ``tab`` (J, C, K, 4) float32 holds each frame's (X, w, var, sqrt var) tables; ``ref_hl``
    (C, K) uint8 the reference's clipped (1) / dark (2) codes; ``upper`` (C,) the
    reference's value at the first code above its dark codes (inf if none); ``ref``
    the reference frame, ``order`` the frames by |log t_j - log t_r| (stable);
    ``ksig`` (J,) k_sigma times each frame's noise scale; ``p`` (bound_factor, rel_tol,
    1e-30, tiny, negative values possible, well_exposed) float32.
    ``out`` (h, W, C) is the merge of all frames. Writes ``cons`` (h, W, C) float32,
    ``count`` uint8, ``excess`` float32, ``viol``/``bound`` bool, all (h, W).
    """
    J = len(frames)
    h, W, C = out.shape
    tiny = p[3]
    for y in nb.prange(h):
        codes = np.empty((J, C), np.int64)
        scratch = np.empty((C, 6), np.float32)
        for x in range(W):
            for j in range(J):
                for c in range(C):
                    codes[j, c] = frames[j][y, x, c]
            n, e, v, low = _consist_px(codes, tab, ref_hl, upper, ref, order, ksig, p, scratch)
            count[y, x] = n
            excess[y, x] = e if n > 0 else np.float32(0.0)
            viol[y, x] = v
            bound[y, x] = _consist_store(cons, y, x, scratch, out, v, low, tiny)


@_compiled
def consistency_lut_rgb(  # noqa: PLR0917  # pragma: no cover
    frames, tab, ref_hl, upper, ref, order, ksig, p, out, cons, count, excess, viol, bound
):
    """:func:`consistency_lut` for three channels, bit for bit.

    The per-channel state of :func:`_consist_px` (bounds, stand-in reference, sums) is
    held in scalars instead of a scratch array, each frame is tested and summed in one
    visit, and the frame loops skip the channel loop: the same operations in the same
    order (:func:`_tol_test`, :func:`_bound_bad`), about 1.5x faster.
    """
    J = len(frames)
    h, W, _ = out.shape
    bf = p[0]
    rel = p[1]
    floor = p[2]
    tiny = p[3]
    negative = p[4] > 0
    well = p[5]
    inf = np.float32(np.inf)
    zero = np.float32(0.0)
    for y in nb.prange(h):
        codes = np.empty((J, 3), np.int64)
        for x in range(W):
            for j in range(J):
                px = frames[j][y, x]
                codes[j, 0] = px[0]
                codes[j, 1] = px[1]
                codes[j, 2] = px[2]
            z0, z1, z2 = codes[ref, 0], codes[ref, 1], codes[ref, 2]
            h0, h1, h2 = ref_hl[0, z0], ref_hl[1, z1], ref_hl[2, z2]
            lo0 = tab[ref, 0, z0, 0] if h0 & 1 else zero
            lo1 = tab[ref, 1, z1, 0] if h1 & 1 else zero
            lo2 = tab[ref, 2, z2, 0] if h2 & 1 else zero
            dark3 = ((h0 & 2) != 0) & ((h1 & 2) != 0) & ((h2 & 2) != 0)
            up0 = upper[0] if dark3 else inf
            up1 = upper[1] if dark3 else inf
            up2 = upper[2] if dark3 else inf
            any_lower = (lo0 > 0) | (lo1 > 0) | (lo2 > 0)
            viol_bits = 0
            if (h0 != 0) | (h1 != 0) | (h2 != 0) | negative:
                for j in range(J):
                    if j == ref:
                        continue
                    ks = ksig[j]
                    bad = _bound_bad(tab, j, 0, codes[j, 0], lo0, up0, bf, ks)
                    bad |= _bound_bad(tab, j, 1, codes[j, 1], lo1, up1, bf, ks)
                    bad |= _bound_bad(tab, j, 2, codes[j, 2], lo2, up2, bf, ks)
                    if bad:
                        viol_bits |= 1 << j
            b0 = b1 = b2 = zero
            for j in range(J):
                if not (viol_bits >> j & 1):
                    b0 = max(b0, tab[j, 0, codes[j, 0], 1])
                    b1 = max(b1, tab[j, 1, codes[j, 1], 1])
                    b2 = max(b2, tab[j, 2, codes[j, 2], 1])
            b0, b1, b2 = b0 * well, b1 * well, b2 * well
            have = False
            rv0 = rv1 = rv2 = rq0 = rq1 = rq2 = zero
            for i in range(J):
                j = order[i]
                if viol_bits >> j & 1:
                    continue
                a, b, c = codes[j, 0], codes[j, 1], codes[j, 2]
                wa, wb, wc = tab[j, 0, a, 1], tab[j, 1, b, 1], tab[j, 2, c, 1]
                if (wa > 0) & (wb > 0) & (wc > 0) & (wa >= b0) & (wb >= b1) & (wc >= b2):
                    rv0, rq0 = tab[j, 0, a, 0], tab[j, 0, a, 2]
                    rv1, rq1 = tab[j, 1, b, 0], tab[j, 1, b, 2]
                    rv2, rq2 = tab[j, 2, c, 0], tab[j, 2, c, 2]
                    have = True
                    break
            n = 0
            e = zero
            s0 = s1 = s2 = d0 = d1 = d2 = zero
            for j in range(J):
                a, b, c = codes[j, 0], codes[j, 1], codes[j, 2]
                x0, w0 = tab[j, 0, a, 0], tab[j, 0, a, 1]
                x1, w1 = tab[j, 1, b, 0], tab[j, 1, b, 1]
                x2, w2 = tab[j, 2, c, 0], tab[j, 2, c, 1]
                bad = False
                if have:
                    ks = ksig[j]
                    ratio_bad = False
                    dev, tol = _tol_test(ks, tab[j, 0, a, 2], rq0, rel, rv0, floor, x0)
                    if dev > tol:
                        ratio_bad = True
                        if w0 > 0:
                            e = max(e, dev / tol)
                    dev, tol = _tol_test(ks, tab[j, 1, b, 2], rq1, rel, rv1, floor, x1)
                    if dev > tol:
                        ratio_bad = True
                        if w1 > 0:
                            e = max(e, dev / tol)
                    dev, tol = _tol_test(ks, tab[j, 2, c, 2], rq2, rel, rv2, floor, x2)
                    if dev > tol:
                        ratio_bad = True
                        if w2 > 0:
                            e = max(e, dev / tol)
                    bad = ratio_bad & (w0 > 0) & (w1 > 0) & (w2 > 0)
                n += bad
                if not (bad or (viol_bits >> j & 1 != 0)):
                    s0 += w0 * x0
                    d0 += w0
                    s1 += w1 * x1
                    d1 += w1
                    s2 += w2 * x2
                    d2 += w2
            count[y, x] = n
            excess[y, x] = e if n > 0 else zero
            violation = viol_bits != 0
            viol[y, x] = violation
            only = ((d0 <= 0) | (d1 <= 0) | (d2 <= 0)) & violation & any_lower
            bound[y, x] = only
            cons[y, x, 0] = s0 / max(d0, tiny) if d0 > 0 else _held(out[y, x, 0], lo0, only)
            cons[y, x, 1] = s1 / max(d1, tiny) if d1 > 0 else _held(out[y, x, 1], lo1, only)
            cons[y, x, 2] = s2 / max(d2, tiny) if d2 > 0 else _held(out[y, x, 2], lo2, only)


@nb.njit(inline="always")
def _held(o, lower, bound_only):  # pragma: no cover - compiled
    """:func:`_consist_store` where no frame is kept: the merge, or the reference's bound."""
    return max(o, lower) if bound_only and lower > 0 else o


@_compiled
def consistency_lut_mosaic(  # noqa: PLR0917  # pragma: no cover
    mosaics, tab, ref_hl, upper, ref, order, ksig, p, out, cons, count, excess, viol, bound
):
    """:func:`consistency_lut` for 2x2 CFA mosaics (2h, 2w), site s a channel.

    Site s = 2 sy + sx of plane pixel (y, x) is mosaic pixel (2y + sy, 2x + sx), as in
    :func:`merge_lut_mosaic`; ``out`` and ``cons`` are (h, w, 4).
    """
    J = len(mosaics)
    h, W, _ = out.shape
    tiny = p[3]
    for y in nb.prange(h):
        codes = np.empty((J, 4), np.int64)
        scratch = np.empty((4, 6), np.float32)
        for x in range(W):
            for j in range(J):
                for s in range(4):
                    codes[j, s] = mosaics[j][2 * y + (s >> 1), 2 * x + (s & 1)]
            n, e, v, low = _consist_px(codes, tab, ref_hl, upper, ref, order, ksig, p, scratch)
            count[y, x] = n
            excess[y, x] = e if n > 0 else np.float32(0.0)
            viol[y, x] = v
            bound[y, x] = _consist_store(cons, y, x, scratch, out, v, low, tiny)


#: False when no cache location was usable: the kernels then compile in each process.
CACHED = _jit.CACHED


@_compiled
def grey_downsampled(chans, k, out):  # pragma: no cover - compiled
    """:func:`grey_mean` halved ``k`` times, in one pass, to the bit.

    The grey image of :func:`grey_mean`, then ``k`` times the 2x2 mean of
    :func:`pipeline.align._kernels.halve` (``0.25 * (((a + b) + c) + d)`` in float32, an
    odd last row or column dropped), without the full-size grey image: each output row
    computes its ``2^k`` input rows of grey in a small buffer and halves them in place.
    ``out`` is (H >> k, W >> k) float32.
    """
    s = 1 << k
    hs, ws = out.shape
    W = chans[0].shape[1]
    n = np.float32(len(chans))
    q = np.float32(0.25)
    for Y in nb.prange(hs):
        buf = np.empty((s, W), np.float32)
        for r in range(s):
            y = Y * s + r
            for x in range(W):
                acc = np.float32(0.0)
                for c in range(len(chans)):
                    acc += np.float32(chans[c][y, x])
                buf[r, x] = acc / n
        rows, cols = s, W
        for _ in range(k):
            rows, cols = rows // 2, cols // 2
            for r in range(rows):
                for x in range(cols):
                    t = buf[2 * r, 2 * x] + buf[2 * r + 1, 2 * x]
                    t += buf[2 * r, 2 * x + 1]
                    t += buf[2 * r + 1, 2 * x + 1]
                    buf[r, x] = q * t
        for x in range(ws):
            out[Y, x] = buf[0, x]


@_compiled
def confidence(radiance, variance, flags, bits, out):  # pragma: no cover - compiled
    """``out = m^2 / (m^2 + v)`` with m, v the means over channels; 0 where ``flags & bits``.

    :attr:`pipeline.merge.result.MergeResult.confidence` in one pass (float32, the sums
    over channels in order, as numpy's mean over the last axis forms them).
    """
    h, w, C = radiance.shape
    n = np.float32(C)
    tiny = np.float32(np.finfo(np.float32).tiny)
    for y in nb.prange(h):
        for x in range(w):
            if flags[y, x] & bits:
                out[y, x] = np.float32(0.0)
                continue
            s = np.float32(0.0)
            v = np.float32(0.0)
            for c in range(C):
                s += radiance[y, x, c]
                v += variance[y, x, c]
            m = s / n
            x2 = m * m
            out[y, x] = x2 / max(x2 + v / n, tiny)
