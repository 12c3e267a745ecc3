"""Collaboration masks: the method's own mechanism, shared by every policy.

- Where2comm (Hu et al., NeurIPS 2022): send where the sender's spatial
  confidence, optionally Gaussian-smoothed (k = 5, sigma = 1), is at least lambda;
  its request variant also needs the receiver's own confidence to be low.
- HydraCollab adaptive collaboration (section IV-C): intermediate where both
  agents are confident, ``1(c_i >= lambda) * 1(c_j >= lambda)``; late where only the
  peer is, ``1(c_j >= lambda) - I^inter``; boundaries Gaussian-smoothed without deleting a
  region (:func:`smooth_regions`: every cell the equations mark stays marked).

All maps are (..., H, W) on the receiver's grid; region codes are the action's
``0`` nothing, ``1`` late, ``2`` intermediate.
"""

from __future__ import annotations

import numba
import numpy as np

from .layout import available_types, own_maps, peer_maps, peer_mask, shape_of

NOTHING, LATE, INTERMEDIATE = 0, 1, 2


def gaussian_kernel(size: int = 5, sigma: float = 1.0) -> np.ndarray:
    """1-D normalised Gaussian taps (size,)."""
    x = np.arange(size) - (size - 1) / 2
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def gaussian_smooth(maps: np.ndarray, size: int = 5, sigma: float = 1.0) -> np.ndarray:
    """Separable Gaussian filter over the last two axes, zero padding; same shape, float64.
    Compiled; :func:`gaussian_smooth_reference` is its numpy twin (the same sums in the same order)."""
    a = np.ascontiguousarray(maps, dtype=bool if maps.dtype == bool else np.float64)  # a mask is read as 0 / 1
    h, w = a.shape[-2:]
    return _smooth_kernel(a.reshape(-1, h, w), gaussian_kernel(size, sigma)).reshape(a.shape)


@numba.njit(cache=True)
def _smooth_kernel(a: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(N, H, W) float64 or bool -> (N, H, W) float64: rows then columns, zero padding, taps summed first to last.
    A row whose inputs are all zero is zero without its sums (the masks are mostly empty)."""
    n, h, w = a.shape
    size = k.shape[0]
    r = size // 2
    line = np.zeros(w + 2 * r)  # one zero-padded row
    rows = np.zeros((h + 2 * r, w))  # the row pass, zero-padded above and below
    busy = np.zeros(h + 2 * r, dtype=np.bool_)  # rows of the row pass holding a nonzero input
    out = np.empty((n, h, w))
    for m in range(n):  # per cell the taps add first to last; the inner loops run along x (vectorised)
        for y in range(h):
            rows[r + y] = 0.0
            busy[r + y] = False
            for x in range(w):
                if a[m, y, x] != 0.0:
                    busy[r + y] = True
                    break
            if not busy[r + y]:
                continue
            line[r : r + w] = a[m, y]
            for t in range(size):
                for x in range(w):
                    rows[r + y, x] += k[t] * line[x + t]
        for y in range(h):
            out[m, y] = 0.0
            near = False
            for t in range(size):
                near = near or busy[y + t]
            if not near:
                continue
            for t in range(size):
                for x in range(w):
                    out[m, y, x] += k[t] * rows[y + t, x]
    return out


def gaussian_smooth_reference(maps: np.ndarray, size: int = 5, sigma: float = 1.0) -> np.ndarray:
    """Numpy reference of :func:`gaussian_smooth`."""
    k = gaussian_kernel(size, sigma)
    r = size // 2
    h, w = maps.shape[-2:]
    pad = [(0, 0)] * (maps.ndim - 2)
    a = np.pad(maps.astype(np.float64), pad + [(0, 0), (r, r)])
    a = sum(k[t] * a[..., :, t : t + w] for t in range(size))
    a = np.pad(a, pad + [(r, r), (0, 0)])
    return sum(k[t] * a[..., t : t + h, :] for t in range(size))


def where2comm_mask(
    peer_conf: np.ndarray, threshold: float, smooth: bool = True, ego_conf: np.ndarray | None = None
) -> np.ndarray:
    """Cells to request (bool, same shape as peer_conf): peer confident, and with
    `ego_conf` given (the request variant), the ego not (request map 1 - c_i)."""
    c = gaussian_smooth(peer_conf) if smooth else peer_conf
    mask = c >= threshold
    if ego_conf is not None:
        mask &= (1.0 - ego_conf) >= threshold
    return mask


def smooth_regions(inter: np.ndarray, late: np.ndarray, keep: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Boundary smoothing of the adaptive masks that never deletes a region (bool, same shapes).

    The paper's whole rule is "a Gaussian filter is applied to smooth boundary regions in both
    I^Inter and I^Late" (section IV-C). Read as a soft closing: every cell the equations mark keeps
    its code, and an unmarked cell joins when the Gaussian-weighted share (k = 5, sigma = 1) of its
    neighbourhood that is marked is at least `keep`; it takes the code with the larger share
    (intermediate on a tie). So notches and one-cell gaps between regions fill and the boundary
    rounds, while a 2x2 region, a 1x3 region or a single confident cell stays as marked (a
    majority vote over the mask alone is an erosion: it deletes them).
    :func:`smooth_regions_reference` is its plain loop; compiled (:func:`_smooth_regions_kernel`, both
    masks in one pass, the filter's sums exactly :func:`gaussian_smooth`'s), its numpy twin is
    :func:`smooth_regions_by_filters`."""
    inter, late = np.asarray(inter, dtype=bool), np.asarray(late, dtype=bool)
    h, w = inter.shape[-2:]
    out_i, out_l = _smooth_regions_kernel(
        np.ascontiguousarray(inter).reshape(-1, h, w),
        np.ascontiguousarray(late).reshape(-1, h, w),
        gaussian_kernel(),
        keep,
    )
    return out_i.reshape(inter.shape), out_l.reshape(inter.shape)


def smooth_regions_by_filters(inter: np.ndarray, late: np.ndarray, keep: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Numpy twin of :func:`smooth_regions`: the two masks filtered by :func:`gaussian_smooth`, then the fill."""
    s_inter, s_late = gaussian_smooth(inter), gaussian_smooth(late)
    fill = ~(inter | late) & (s_inter + s_late >= keep)
    return inter | (fill & (s_inter >= s_late)), late | (fill & (s_inter < s_late))


@numba.njit(cache=True)
def _smooth_regions_kernel(inter, late, k, keep):
    """Kernel of :func:`smooth_regions` on (N, H, W) bool masks: per map, the row pass of both masks
    (all-zero rows skipped), then per output row the column pass where a marked row is near, and the
    fill rule; the sums are :func:`_smooth_kernel`'s, in its order."""
    n, h, w = inter.shape
    size = k.shape[0]
    r = size // 2
    out_i, out_l = inter.copy(), late.copy()
    rows = np.zeros((2, h + 2 * r, w))  # the row pass of each mask, zero-padded above and below
    busy = np.zeros((2, h + 2 * r), dtype=np.bool_)
    line = np.zeros(w + 2 * r)
    s = np.zeros((2, w))
    for m in range(n):
        any_busy = False
        for y in range(h):
            for q in range(2):
                a = inter if q == 0 else late
                rows[q, r + y] = 0.0
                busy[q, r + y] = False
                for x in range(w):
                    if a[m, y, x]:
                        busy[q, r + y] = True
                        break
                if not busy[q, r + y]:
                    continue
                any_busy = True
                for x in range(w):
                    line[r + x] = 1.0 if a[m, y, x] else 0.0
                for t in range(size):
                    for x in range(w):
                        rows[q, r + y, x] += k[t] * line[x + t]
        if not any_busy:
            continue
        for y in range(h):
            near = False
            for q in range(2):
                s[q] = 0.0
                nq = False
                for t in range(size):
                    nq = nq or busy[q, y + t]
                if not nq:
                    continue
                near = True
                for t in range(size):
                    for x in range(w):
                        s[q, x] += k[t] * rows[q, y + t, x]
            if not near:
                continue
            for x in range(w):
                if not (inter[m, y, x] or late[m, y, x]) and s[0, x] + s[1, x] >= keep:
                    if s[0, x] >= s[1, x]:
                        out_i[m, y, x] = True
                    else:
                        out_l[m, y, x] = True
    return out_i, out_l


def smooth_regions_reference(inter: np.ndarray, late: np.ndarray, keep: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Plain-loop reference of :func:`smooth_regions` on one (H, W) pair of masks."""
    k = gaussian_kernel()
    r = len(k) // 2
    h, w = inter.shape
    out_inter, out_late = inter.copy(), late.copy()
    for y in range(h):
        for x in range(w):
            if inter[y, x] or late[y, x]:
                continue
            s_i = s_l = 0.0
            for dy in range(-r, r + 1):
                for dx in range(-r, r + 1):
                    yy, xx = y + dy, x + dx
                    if 0 <= yy < h and 0 <= xx < w:
                        s_i += k[dy + r] * k[dx + r] * inter[yy, xx]
                        s_l += k[dy + r] * k[dx + r] * late[yy, xx]
            if s_i + s_l >= keep:
                out_inter[y, x], out_late[y, x] = s_i >= s_l, s_i < s_l
    return out_inter, out_late


def adaptive_masks(
    ego_conf: np.ndarray, peer_conf: np.ndarray, threshold: float, smooth: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """(intermediate, late) bool masks of HydraCollab's collaboration identification (IV-C):
    I^Inter = 1(c_i >= lambda) * 1(c_j >= lambda), I^Late = 1(c_j >= lambda) - I^Inter, then the
    boundaries smoothed by :func:`smooth_regions` (a superset of the unsmoothed masks)."""
    ego = ego_conf >= threshold
    peer = peer_conf >= threshold
    inter = ego & peer
    late = peer & ~inter
    if smooth:
        inter, late = smooth_regions(inter, late)
    return inter, late


def regions_from_masks(inter: np.ndarray, late: np.ndarray) -> np.ndarray:
    """Region codes (int64, same shape) from intermediate and late masks."""
    out = np.zeros(inter.shape, dtype=np.int64)
    out[late] = LATE
    out[inter] = INTERMEDIATE
    return out


def adaptive_regions(obs: dict, request: np.ndarray, threshold: float, smooth: bool = True) -> np.ndarray:
    """Regions (..., P, H, W) from the adaptive masks on the types each agent requests.

    `obs` holds one agent's observation or a batch of them (leading dims ``...``: own
    (..., T, H, W), peers (..., P, T, H, W), peer_mask (..., P), available (..., (P + 1) T));
    request (..., P, T) bool. Per live peer with a request: c_j = the max of its requested
    types' maps; c_i = the ego's max over the same types where it has them, else its
    best own map. Every policy that gates types and lets the method pick the cells
    (the rule and the learned gate) calls this one function; it is batched (no loop
    over samples) and :func:`adaptive_regions_reference` is its plain loop.
    """
    peers, own = peer_maps(obs), own_maps(obs)
    request = np.asarray(request, dtype=bool)
    own_av = available_types(obs)[0]  # (..., T)
    asked = peer_mask(obs) & request.any(axis=-1)  # (..., P)
    mine = request & own_av[..., None, :]  # (..., P, T): requested types the ego has
    best_own = own.max(axis=-3)[..., None, :, :]  # (..., 1, H, W)
    if (request.sum(axis=-1) <= 1).all():  # one type a slot (a gate's options): its maps, no max over T
        n_p, (n_t, h, w) = request.shape[-2], peers.shape[-3:]
        t = request.argmax(axis=-1).reshape(-1)  # (N,) per (sample, slot); a slot asking nothing: NOTHING
        n = np.arange(len(t))
        peer = peers.reshape(-1, n_t, h, w)[n, t].reshape(request.shape[:-1] + (h, w))
        ego_same = own.reshape(-1, n_t, h, w)[n // n_p, t].reshape(request.shape[:-1] + (h, w))
    else:
        peer = np.where(request[..., None, None], peers, -np.inf).max(axis=-3)  # (..., P, H, W)
        ego_same = np.where(mine[..., None, None], own[..., None, :, :, :], -np.inf).max(axis=-3)
    ego = np.where(mine.any(axis=-1)[..., None, None], ego_same, best_own)
    inter, late = adaptive_masks(ego, peer, threshold, smooth)
    regions = regions_from_masks(inter, late)
    regions[~asked] = NOTHING
    return regions


def adaptive_regions_reference(obs: dict, request: np.ndarray, threshold: float, smooth: bool = True) -> np.ndarray:
    """Plain-loop reference of :func:`adaptive_regions` for one agent: regions (P, H, W)."""
    p, t, h, w = shape_of(obs)
    own_av = available_types(obs)[0]
    best_own = own_maps(obs).max(axis=0)
    regions = np.zeros((p, h, w), dtype=np.int64)
    live = peer_mask(obs)
    for k in np.nonzero(live & request.any(axis=1))[0]:
        types = np.nonzero(request[k])[0]
        peer = peer_maps(obs)[k, types].max(axis=0)
        mine = types[own_av[types]]
        ego = own_maps(obs)[mine].max(axis=0) if len(mine) else best_own
        inter, late = adaptive_masks(ego, peer, threshold, smooth)
        regions[k] = regions_from_masks(inter, late)
    return regions
