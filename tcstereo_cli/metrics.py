"""Per-frame accuracy and temporal-consistency metrics of disparity maps (pure numpy, no I/O).

Conventions (see ``geometry/camera.py``): disparity in pixels of the left view,
positive, ``0`` = invalid; pixel centres at integer coordinates; poses are
``T_world_cam`` 4x4 float64.

Accuracy (per frame, over valid ground-truth pixels ``gt`` finite, ``> 0``,
``< max_disp`` when given, and inside ``mask``):

* ``epe``   mean absolute error ``|d - g|``, px;
* ``bad1``  % of pixels with error ``> 1`` px;
* ``bad3``  % of pixels with error ``> 3`` px;
* ``d1``    KITTI D1: % of pixels with error ``> 3`` px **and** ``> 5 %`` of ``g``;
* ``density`` % of those pixels with a prediction (finite and ``> 0``);
* ``n_valid`` number of pixels counted.

A missing prediction (``0``, negative or non-finite) is scored as ``0``, so it
counts with its full error ``g``.

Temporal consistency between frames ``t`` and ``t+1`` (paper Sec. 4.3, and the
reference's ``temporal_consistency_eval`` branch, SPEC section 9):

1. the prediction of ``t+1`` is lifted to 3-D in camera ``t+1``
   (``z = B fx / max(d, 1e-3)``), moved into camera ``t`` and turned back into
   a disparity *value* ``B fx / z`` -- still on the ``t+1`` pixel grid;
2. for every pixel ``p`` of frame ``t`` its position in frame ``t+1`` is
   found: ``p + flow(p)`` with ground-truth flow (pixels hidden in ``t+1`` left
   out by the flow's validity mask), else by the static-scene projection of
   ``p`` with the ground-truth disparity of ``t`` and the poses (pixels hidden in
   ``t+1`` left out by a z-buffer test against the ground truth of ``t+1`` when
   it is given, else kept);
3. the map of step 1 is sampled there bilinearly, giving ``d~(t+1)``.

Then ``|Δd| = |d~(t+1) - d(t)|`` and ``Δe = |d~(t+1) - g(t)| - |d(t) - g(t)|``,
``ReLU(Δe) = max(Δe, 0)``; a hole in either prediction counts as ``0``, and the
temporal ``density`` is the % of the pixels where both hold a disparity.

Pooling over frames (:func:`aggregate`), as the reference does (SPEC 4 and 9):

* ``epe``: the mean of the per-frame means (frames without valid pixels skipped);
* rates (``bad1``, ``bad3``, ``d1``, ``density``): pixel-weighted, i.e. bad
  pixels over valid pixels pooled over all frames;
* temporal quantities (means and rates): the mean over all valid pixels of all
  frame pairs (each pair weighted by its number of valid pixels).

All rates are percentages in ``[0, 100]``; a quantity with no valid pixel is NaN.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Literal

import numpy as np

from tcstereo_cli.geometry.camera import StereoCalibration, project, unproject
from tcstereo_cli.geometry.pose import relative_pose, transform_points

__all__ = [
    "aggregate",
    "align_next_to_current",
    "bilinear_sample",
    "depth_edges",
    "disparity_metrics",
    "ground_truth_consistency",
    "pixels_in_view",
    "region_metrics",
    "self_consistency",
    "temporal_metrics",
    "valid_disparity",
]

# Smallest disparity used when lifting a prediction to depth (as the reference).
_MIN_DISP = 1e-3
# Bilinear taps whose weight is at most this do not contribute (so a position on
# the last row/column, or one off an integer by rounding noise, still counts).
_TAP_EPS = 1e-6
# Visibility test of the static-scene projection (:func:`_hidden_in_next`): a surface of frame t+1 hides
# a projected point only where its disparity exceeds the point's by more than this fraction.
_VIS_REL_TOL = 1e-2


def _check_map(name: str, a: np.ndarray, shape: tuple[int, int] | None = None) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2:
        raise ValueError(f"{name}: expected shape [H, W], got {list(a.shape)}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name}: expected shape {list(shape)}, got {list(a.shape)}")
    return a


def _check_pose(name: str, T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected shape [4, 4], got {list(T.shape)}")
    return T


def valid_disparity(disp: np.ndarray, max_disp: float | None = None) -> np.ndarray:
    """Pixels holding a usable disparity: finite, ``> 0`` and ``< max_disp`` when given.

    Args:
        disp: ``[H, W]`` disparity, px.
        max_disp: exclusive upper bound, px, or ``None``.
    Returns:
        ``[H, W]`` bool.
    """
    d = np.asarray(disp, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(d) & (d > 0)
        if max_disp is not None:
            ok &= d < max_disp
    return ok


def _pct(mask: np.ndarray, n: int) -> float:
    return 100.0 * float(np.count_nonzero(mask)) / n if n else float("nan")


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if x.size else float("nan")


def disparity_metrics(
    pred: np.ndarray,
    gt: np.ndarray,
    mask: np.ndarray | None = None,
    max_disp: float | None = None,
) -> dict[str, float]:
    """Accuracy of one disparity map against ground truth.

    Args:
        pred: ``[H, W]`` predicted disparity, px (``<= 0`` / non-finite = no prediction, scored as 0).
        gt: ``[H, W]`` ground-truth disparity, px (``0`` / non-finite = invalid).
        mask: optional ``[H, W]`` bool, pixels to score (e.g. non-occluded).
        max_disp: optional exclusive upper bound on ``gt``, px.
    Returns:
        ``{"epe", "bad1", "bad3", "d1", "density", "n_valid"}`` (px, %, %, %, %, count);
        NaN for every quantity when no pixel is valid.

    Example:
        >>> r = disparity_metrics(np.array([[10.0, 104.0]]), np.array([[10.5, 100.0]]))
        >>> r["epe"], r["bad3"], r["d1"]
        (2.25, 50.0, 0.0)
    """
    gt = _check_map("disparity_metrics gt", gt)
    pred = _check_map("disparity_metrics pred", pred, gt.shape)
    valid = valid_disparity(gt, max_disp)
    if mask is not None:
        valid &= _check_map("disparity_metrics mask", mask, gt.shape).astype(bool)
    g = gt[valid].astype(np.float64)
    p = pred[valid].astype(np.float64)
    has_pred = np.isfinite(p) & (p > 0)
    p = np.where(has_pred, p, 0.0)
    err = np.abs(p - g)
    n = int(g.size)
    return {
        "epe": _mean(err),
        "bad1": _pct(err > 1.0, n),
        "bad3": _pct(err > 3.0, n),
        "d1": _pct((err > 3.0) & (err > 0.05 * g), n),
        "density": _pct(has_pred, n),
        "n_valid": n,
    }


def region_metrics(
    pred: np.ndarray,
    gt: np.ndarray,
    occ: np.ndarray | None = None,
    max_disp: float | None = None,
) -> dict[str, dict[str, float]]:
    """:func:`disparity_metrics` over all pixels and, with an occlusion mask, non-occluded / occluded ones.

    Args:
        pred, gt: ``[H, W]`` disparity, px.
        occ: optional ``[H, W]`` bool, ``True`` = occluded in the right view.
    Returns:
        ``{"all": {...}}``, plus ``"noc"`` and ``"occ"`` when ``occ`` is given.
    """
    out = {"all": disparity_metrics(pred, gt, max_disp=max_disp)}
    if occ is not None:
        occ = _check_map("region_metrics occ", occ, np.shape(gt)).astype(bool)
        out["noc"] = disparity_metrics(pred, gt, mask=~occ, max_disp=max_disp)
        out["occ"] = disparity_metrics(pred, gt, mask=occ, max_disp=max_disp)
    return out


def depth_edges(gt: np.ndarray, jump: float = 1.0, radius: int = 3) -> np.ndarray:
    """Valid ground-truth pixels near a depth edge: within ``radius`` px (a square of side
    ``2 radius + 1``) of a pixel that has a valid 4-neighbour whose disparity differs by more
    than ``jump`` px. Both pixels of such a pair are edge pixels.

    Args:
        gt: ``[H, W]`` ground-truth disparity, px (invalid as in :func:`valid_disparity`).
        jump: disparity step, px, that makes an edge.
        radius: how far, px, the edge region reaches from the edge.
    Returns:
        ``[H, W]`` bool, ``False`` wherever ``gt`` is invalid.
    """
    g = _check_map("depth_edges gt", gt).astype(np.float64)
    ok = valid_disparity(g)
    g0 = np.where(ok, g, 0.0)
    cut_x = ok[:, 1:] & ok[:, :-1] & (np.abs(g0[:, 1:] - g0[:, :-1]) > jump)  # between x and x+1
    cut_y = ok[1:, :] & ok[:-1, :] & (np.abs(g0[1:, :] - g0[:-1, :]) > jump)  # between y and y+1
    edge = np.zeros(g.shape, dtype=bool)
    edge[:, 1:] |= cut_x
    edge[:, :-1] |= cut_x
    edge[1:, :] |= cut_y
    edge[:-1, :] |= cut_y
    if radius > 0:
        from scipy.ndimage import maximum_filter

        edge = maximum_filter(edge, size=2 * radius + 1, mode="constant", cval=False)
    return edge & ok


def _bilinear_taps(
    shape: tuple[int, int], xy: np.ndarray
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """The four bilinear taps of sub-pixel positions in an image of ``shape`` (pixel centres at integers).

    Args:
        shape: ``(H, W)`` of the image.
        xy: ``[..., 2]`` float64 positions ``(x, y)``, px; a non-finite position gets taps outside the image.
    Yields:
        ``(row [...] int64, col [...] int64, weight [...] float64, inside [...] bool)`` per tap: its
        indices clipped into the image (safe to index with; meaningful only where ``inside``), its
        bilinear weight, and whether it lies in the image.
    """
    h, w = shape
    finite = np.isfinite(xy[..., 0]) & np.isfinite(xy[..., 1])
    x = np.where(finite, xy[..., 0], -10.0)
    y = np.where(finite, xy[..., 1], -10.0)
    x0 = np.floor(x)
    y0 = np.floor(y)
    ax = x - x0
    ay = y - y0
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    for dx, dy, wt in (
        (0, 0, (1 - ax) * (1 - ay)),
        (1, 0, ax * (1 - ay)),
        (0, 1, (1 - ax) * ay),
        (1, 1, ax * ay),
    ):
        xi = x0 + dx
        yi = y0 + dy
        inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
        yield np.clip(yi, 0, h - 1), np.clip(xi, 0, w - 1), wt, inside


def bilinear_sample(
    image: np.ndarray,
    valid: np.ndarray,
    xy: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Sample ``image`` bilinearly at sub-pixel positions (pixel centres at integers).

    A sample is valid when its position is finite and every tap with a non-zero
    weight (``> 1e-6``) lies inside the image and is valid: the reference's
    "bilinearly sampled validity equals exactly 1" (``align_corners=True``), except
    where rounding leaves a tap on an invalid pixel a weight of at most 1e-6, which the
    reference's exact test refuses and this counts (an audit measured 3 of 69,850
    pixels of a generated ``easy`` sequence, 0.004 %).

    Args:
        image: ``[H, W]`` values.
        valid: ``[H, W]`` bool.
        xy: ``[..., 2]`` positions ``(x, y)`` in pixels.
    Returns:
        ``(values [...] float64, ok [...] bool)``; ``values`` is 0 where not ok.
    """
    image = _check_map("bilinear_sample image", image)
    valid = _check_map("bilinear_sample valid", valid, image.shape).astype(bool)
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim < 1 or xy.shape[-1] != 2:
        raise ValueError(f"bilinear_sample xy: expected shape [..., 2], got {list(xy.shape)}")
    x, y = xy[..., 0], xy[..., 1]
    ok = np.isfinite(x) & np.isfinite(y)
    values = np.zeros(x.shape, dtype=np.float64)
    total = np.zeros(x.shape, dtype=np.float64)
    img = image.astype(np.float64)
    for yi, xi, wt, inside in _bilinear_taps(image.shape, xy):
        used = wt > _TAP_EPS
        tap_ok = inside & valid[yi, xi]
        ok &= ~used | tap_ok
        take = used & tap_ok
        wt = np.where(take, wt, 0.0)
        values += wt * np.where(take, img[yi, xi], 0.0)  # 0 * NaN of a skipped tap would spoil the sum
        total += wt
    values = np.where(ok, values / np.where(total > 0, total, 1.0), 0.0)
    return values, ok


def _pixel_grid(h: int, w: int) -> np.ndarray:
    x, y = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    return np.stack([x, y], axis=-1)


def _hidden_in_next(gt_disp_next: np.ndarray, xy: np.ndarray, disp_in_next: np.ndarray,
                    testable: np.ndarray) -> np.ndarray:
    """Points hidden in frame ``t+1``: a z-buffer test of projected points against ``t+1``'s ground truth.

    The rule is the generator's for ``flow_valid`` (:func:`tcstereo_cli.synth.renderer.visibility`):
    a point is hidden only where a surface *nearer* than it, beyond a tolerance, covers its position
    in the other camera (one-sided: a surface there no nearer than the point is the point's own). The
    generator casts an exact ray at that position, and its tolerance (``2e-4`` relative + 0.1 mm)
    absorbs float32 rounding only; here the surface is read off a map sampled on the pixel grid, so:

    * the tolerance is 1 % of the point's disparity. Bilinear sampling is exact on a plane, slanted
      or not (disparity is affine in the image there), but errs on curved surfaces and at creases
      (room corners, box edges): visible points that 0 % would drop were off by a median 0.3 %
      (90th percentile 0.6-4 %) on generated ``easy``/``hard`` sequences, against their flow masks;
      an occluder is nearer by far more;
    * at a depth edge the taps straddle two surfaces and the sample blends them; the position is
      taken to lie on the nearer surface only when the sample is nearer to the nearest tap's disparity
      than to the point's own, i.e. the edge is put halfway between the pixel centres (the ground truth
      comes from each pixel's centre ray, so that is where it lies on average). Dropping every blend
      instead would drop the visible background beside each occluder, which the flow path keeps.

    Measured on generated 240x180 and 320x240 sequences (``easy``, ``hard``), static pixels: it
    disagrees with the flow masks on at most 0.3 % of the pixels counted each way (visible ones
    dropped, hidden ones kept), mostly within a pixel of a depth edge, and ground truth scored as the
    prediction gets the |Δd| of the flow path to within 0.01 px.

    Args:
        gt_disp_next: ``[H, W]`` ground-truth disparity of frame ``t+1``, px (invalid as in
            :func:`valid_disparity`).
        xy: ``[..., 2]`` positions of the points in frame ``t+1``, px (non-finite: not in view).
        disp_in_next: ``[...]`` the points' own disparity in camera ``t+1``, ``B fx / z``, px.
        testable: ``[...]`` bool, the points scored (ground truth of ``t`` valid and within
            ``max_disp``, in front of camera ``t+1``): only these are tested and counted in the
            majority rule below (a pixel without ground truth, projected at a made-up depth, would
            land behind whatever surface is there and tip the rule).
    Returns:
        ``[...]`` bool, ``True`` = hidden. A point whose position is out of view, or has a tap
        without ground truth, cannot be tested and is not hidden. Where the test would hide more
        than half of the points it can test, the poses do not fit the ground truth (a camera moved
        the wrong way puts every point off its surface: occlusion hides a minority), and no point is
        hidden: the misalignment is then scored, as the flow path scores it, and eval's pose check
        says the poses do not fit.
    """
    g = gt_disp_next.astype(np.float64)
    surface, known = bilinear_sample(g, valid_disparity(g), xy)
    known &= testable
    nearest = np.full(known.shape, -np.inf)
    for yi, xi, wt, inside in _bilinear_taps(g.shape, xy):
        nearest = np.where((wt > _TAP_EPS) & inside, np.maximum(nearest, g[yi, xi]), nearest)
    gap = surface - disp_in_next
    with np.errstate(invalid="ignore"):
        hidden = known & (gap > _VIS_REL_TOL * disp_in_next) & (gap > 0.5 * (nearest - disp_in_next))
    if 2 * int(hidden.sum()) > int(known.sum()):  # most of the view "behind" t+1's surface: the poses
        return np.zeros_like(hidden)  # do not fit the ground truth, and misalignment is no occlusion
    return hidden


def _project_to_next(disp_t: np.ndarray, valid: np.ndarray, T_t: np.ndarray, T_n: np.ndarray,
                     calib: StereoCalibration) -> tuple[np.ndarray, np.ndarray]:
    """The static-scene projection of the pixels of frame ``t`` into frame ``t+1``.

    Args:
        disp_t: ``[H, W]`` disparity of frame ``t``, px (depth ``B fx / d``).
        valid: ``[H, W]`` bool, the pixels of ``disp_t`` to project (the others at depth ``B fx``).
        T_t, T_n: ``[4, 4]`` camera-to-world poses of frames ``t`` and ``t+1``.
        calib: intrinsics and baseline.
    Returns:
        ``(xy [H, W, 2] px in frame t+1, NaN behind its camera; z [H, W] depth in camera t+1, m)``.
    """
    z_t = calib.fx * calib.baseline_m / np.where(valid, disp_t, 1.0)
    pts_next = transform_points(relative_pose(T_t, T_n), unproject(z_t, calib.K))
    return project(pts_next, calib.K)


def pixels_in_view(
    disp_t: np.ndarray,
    T_world_cam_t: np.ndarray,
    T_world_cam_next: np.ndarray,
    calib: StereoCalibration,
    max_disp: float | None = None,
) -> np.ndarray:
    """The pixels of frame ``t`` that the poses keep in view in frame ``t+1``: those with a disparity
    whose static-scene projection (as :func:`align_next_to_current` projects them) lies in front of
    camera ``t+1`` and within its pixel centres (``0 <= x <= W - 1``, ``0 <= y <= H - 1``), whether
    seen there or hidden. Poses in other units than the baseline (millimetres for metres) or of
    another sequence leave none.

    Args:
        disp_t: ``[H, W]`` disparity of frame ``t`` (ground truth or prediction), px.
        T_world_cam_t, T_world_cam_next: ``[4, 4]`` camera-to-world poses of the left camera.
        calib: intrinsics and baseline.
        max_disp: optional exclusive upper bound on valid ``disp_t``, px.
    Returns:
        ``[H, W]`` bool, ``False`` where ``disp_t`` is invalid (:func:`valid_disparity`).

    Example:
        >>> c = StereoCalibration(10.0, 10.0, 1.0, 0.5, 0.1)  # d = 1 px: 1 m away
        >>> T_next = np.eye(4); T_next[0, 3] = 0.1  # the camera 0.1 m right: the scene 1 px left
        >>> pixels_in_view(np.ones((2, 3)), np.eye(4), T_next, c).astype(int).tolist()
        [[0, 1, 1], [0, 1, 1]]
    """
    d = _check_map("pixels_in_view disp_t", disp_t).astype(np.float64)
    T_t = _check_pose("pixels_in_view T_world_cam_t", T_world_cam_t)
    T_n = _check_pose("pixels_in_view T_world_cam_next", T_world_cam_next)
    valid = valid_disparity(d, max_disp)
    xy, z = _project_to_next(d, valid, T_t, T_n, calib)
    h, w = d.shape
    with np.errstate(invalid="ignore"):
        inside = (xy[..., 0] >= 0) & (xy[..., 0] <= w - 1) & (xy[..., 1] >= 0) & (xy[..., 1] <= h - 1)
    return valid & (z > 0) & inside


def align_next_to_current(
    pred_next: np.ndarray,
    T_world_cam_t: np.ndarray,
    T_world_cam_next: np.ndarray,
    calib: StereoCalibration,
    gt_disp_t: np.ndarray | None = None,
    flow_t_to_next: np.ndarray | None = None,
    flow_valid: np.ndarray | None = None,
    max_disp: float | None = None,
    lift_holes: bool = True,
    gt_disp_next: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Bring the disparity of frame ``t+1`` onto the pixels and into the camera of frame ``t``.

    Order as in the reference (SPEC section 9): first the whole ``t+1`` map is
    converted into disparity values of camera ``t`` (on the ``t+1`` grid), then
    that map is sampled at each ``t`` pixel's position in ``t+1``.

    Positions: ``p + flow_t_to_next(p)`` when flow is given (follows moving
    objects), else the static-scene projection of ``p`` with ``gt_disp_t``
    (depth ``B fx / g``, moved by ``T_next_t``, projected with ``K``).

    Pixels of ``t`` hidden in ``t+1``: with flow, its validity mask drops them (as the reference's
    does). The projection cannot see them by itself: a hidden pixel is compared with whatever surface
    covers its position in ``t+1``. Given ``gt_disp_next``, the projection drops them by a z-buffer
    test (:func:`_hidden_in_next`: the ground truth of ``t+1`` there is nearer than the projected
    point by more than 1 %, the edge of an occluder put halfway between pixel centres), and so agrees
    with the flow path on static scenes; without it, hidden pixels are kept (the behaviour before
    ``gt_disp_next`` existed).

    As in the reference, every ``t+1`` pixel is lifted, a hole (0, NaN, negative) as the
    smallest disparity ``1e-3``: a prediction that leaves a pixel out is scored, not excused
    (``lift_holes=False``: holes contribute nothing, and a pixel whose taps meet one is invalid).

    Args:
        pred_next: ``[H, W]`` predicted disparity of frame ``t+1``, px.
        T_world_cam_t, T_world_cam_next: ``[4, 4]`` camera-to-world poses of the left camera.
        calib: intrinsics and baseline (both frames).
        gt_disp_t: ``[H, W]`` ground-truth (or, for self-consistency, predicted)
            disparity of frame ``t``, px; needed without flow; when given, its
            invalid pixels are invalid in the output.
        flow_t_to_next: optional ``[H, W, 2]`` optical flow ``(dx, dy)`` from ``t`` to ``t+1``, px.
        flow_valid: optional ``[H, W]`` bool, ``True`` where the flow is valid.
        max_disp: optional exclusive upper bound on valid ``gt_disp_t``, px.
        lift_holes: lift holes of ``pred_next`` as ``1e-3`` (the reference), or leave them out.
        gt_disp_next: optional ``[H, W]`` ground-truth disparity of frame ``t+1``, px (0 = none),
            for the visibility test of the projection; unused (but shape-checked) with flow.
    Returns:
        ``(aligned [H, W] float32 px, valid [H, W] bool)``; ``aligned`` is 0 where not valid.
        Valid: the position is in view with every contributing tap in front of camera
        ``t``, the flow valid when given, ``gt_disp_t`` valid when given, and, projecting with
        ``gt_disp_next``, the point not hidden in ``t+1``.
    Raises:
        ValueError: bad shapes, or neither ``gt_disp_t`` nor ``flow_t_to_next`` given.
    """
    aligned, ok, _ = _align(pred_next, T_world_cam_t, T_world_cam_next, calib, gt_disp_t, flow_t_to_next,
                            flow_valid, max_disp, lift_holes, gt_disp_next=gt_disp_next)
    return aligned, ok


def _align(
    pred_next: np.ndarray,
    T_world_cam_t: np.ndarray,
    T_world_cam_next: np.ndarray,
    calib: StereoCalibration,
    gt_disp_t: np.ndarray | None = None,
    flow_t_to_next: np.ndarray | None = None,
    flow_valid: np.ndarray | None = None,
    max_disp: float | None = None,
    lift_holes: bool = True,
    with_held: bool = False,
    gt_disp_next: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`align_next_to_current`, and with ``with_held`` the aligned pixels whose every contributing
    tap is a prediction of frame ``t+1``, not a hole lifted as ``1e-3`` (bool ``[H, W]``; else None)."""
    pred_next = _check_map("align_next_to_current pred_next", pred_next)
    shape = pred_next.shape
    h, w = shape
    T_t = _check_pose("align_next_to_current T_world_cam_t", T_world_cam_t)
    T_n = _check_pose("align_next_to_current T_world_cam_next", T_world_cam_next)
    K = calib.K
    fb = calib.fx * calib.baseline_m

    # 1. t+1 prediction -> 3-D in camera t+1 -> camera t -> disparity value, on the t+1 grid.
    d_src = pred_next.astype(np.float64)
    has = valid_disparity(d_src)
    z_src = fb / np.maximum(np.where(has, d_src, 0.0), _MIN_DISP)
    pts_t = transform_points(relative_pose(T_n, T_t), unproject(z_src, K))
    with np.errstate(divide="ignore", invalid="ignore"):
        d_conv = fb / pts_t[..., 2]
    src_ok = np.isfinite(d_conv) & (d_conv > 0) & (has | lift_holes)
    d_conv = np.where(src_ok, d_conv, 0.0)

    # 2. Where each pixel of frame t lies in frame t+1.
    target_ok = np.ones(shape, dtype=bool)
    if gt_disp_next is not None:
        gt_disp_next = _check_map("align_next_to_current gt_disp_next", gt_disp_next, shape)
    if gt_disp_t is not None:
        g = _check_map("align_next_to_current gt_disp_t", gt_disp_t, shape).astype(np.float64)
        target_ok &= valid_disparity(g, max_disp)
    if flow_t_to_next is not None:
        flow = np.asarray(flow_t_to_next, dtype=np.float64)
        if flow.shape != (h, w, 2):
            raise ValueError(f"align_next_to_current flow_t_to_next: expected shape [{h}, {w}, 2], got {list(flow.shape)}")
        xy = _pixel_grid(h, w) + flow
        if flow_valid is not None:
            target_ok &= _check_map("align_next_to_current flow_valid", flow_valid, shape).astype(bool)
    elif gt_disp_t is not None:
        xy, z_next = _project_to_next(g, target_ok, T_t, T_n, calib)
        target_ok &= z_next > 0
        if gt_disp_next is not None:
            with np.errstate(divide="ignore"):
                target_ok &= ~_hidden_in_next(gt_disp_next, xy, fb / z_next, target_ok)
    else:
        raise ValueError("align_next_to_current: give gt_disp_t (static-scene projection) or flow_t_to_next")

    # 3. Sample the converted map there.
    aligned, ok = bilinear_sample(d_conv, src_ok, xy)
    ok &= target_ok
    held = bilinear_sample(d_conv, src_ok & has, xy)[1] & ok if with_held else None
    return np.where(ok, aligned, 0.0).astype(np.float32), ok, held


def _temporal_stats(dd: np.ndarray, de: np.ndarray, held: np.ndarray) -> dict[str, float]:
    n = int(dd.size)
    return {
        "abs_dd": _mean(dd),
        "abs_dd_gt1": _pct(dd > 1.0, n),
        "abs_dd_gt3": _pct(dd > 3.0, n),
        "relu_de": _mean(np.maximum(de, 0.0)),
        "de_gt1": _pct(de > 1.0, n),
        "de_gt3": _pct(de > 3.0, n),
        "de_gt5": _pct(de > 5.0, n),
        "density": _pct(held, n),
        "n_valid": n,
    }


def temporal_metrics(
    pred_t: np.ndarray,
    pred_next: np.ndarray,
    gt_t: np.ndarray,
    T_world_cam_t: np.ndarray,
    T_world_cam_next: np.ndarray,
    calib: StereoCalibration,
    flow_t_to_next: np.ndarray | None = None,
    flow_valid: np.ndarray | None = None,
    occ: np.ndarray | None = None,
    max_disp: float | None = None,
    gt_disp_next: np.ndarray | None = None,
) -> dict[str, dict[str, float]]:
    """Temporal consistency of the predictions of frames ``t`` and ``t+1`` (paper's ``|Δd|`` and ``ReLU(Δe)``),
    as the reference computes them (SPEC section 9).

    Every pixel of ``t`` with valid ground truth (and valid flow) whose match lies in view
    counts; a hole in either prediction is disparity 0, as the accuracy metrics score it.
    Without flow, give ``gt_disp_next`` so that pixels hidden in ``t+1`` are left out as the
    flow's mask leaves them out (:func:`align_next_to_current`); without it they are compared
    with the surface that hides them (ground truth scored as the prediction then shows |Δd| at
    every occluder's edge).

    Args:
        pred_t, pred_next: ``[H, W]`` predicted disparity of ``t`` and ``t+1``, px.
        gt_t: ``[H, W]`` ground-truth disparity of ``t``, px (0 = invalid).
        T_world_cam_t, T_world_cam_next: ``[4, 4]`` camera-to-world poses.
        calib: intrinsics and baseline.
        flow_t_to_next, flow_valid: optional ground-truth flow ``[H, W, 2]`` and its
            validity ``[H, W]`` bool; without flow the static-scene projection is used.
        occ: optional ``[H, W]`` bool, ``True`` = occluded pixel of frame ``t``.
        max_disp: optional exclusive upper bound on valid ground truth, px.
        gt_disp_next: optional ``[H, W]`` ground-truth disparity of ``t+1``, px (0 = invalid): the
            visibility test of the static-scene projection; unused with flow.
    Returns:
        ``{"all": stats}`` plus ``{"occ": stats}`` when ``occ`` is given, with
        ``stats = {"abs_dd" (px), "abs_dd_gt1", "abs_dd_gt3" (%), "relu_de" (px),
        "de_gt1", "de_gt3", "de_gt5" (%), "density" (%), "n_valid"}`` over the pixels valid in the
        alignment (:func:`align_next_to_current`); ``density``: the share of them where both
        predictions hold a disparity (frame ``t``'s, and every tap of ``t+1``'s sampled), the rest
        being holes scored as 0.
    """
    gt_t = _check_map("temporal_metrics gt_t", gt_t)
    pred_t = _check_map("temporal_metrics pred_t", pred_t, gt_t.shape)
    _check_map("temporal_metrics pred_next", pred_next, gt_t.shape)
    aligned, valid, held_next = _align(
        pred_next, T_world_cam_t, T_world_cam_next, calib,
        gt_disp_t=gt_t, flow_t_to_next=flow_t_to_next, flow_valid=flow_valid, max_disp=max_disp, with_held=True,
        gt_disp_next=gt_disp_next,
    )
    assert held_next is not None
    held = held_next & valid_disparity(pred_t)
    a = aligned.astype(np.float64)
    d = np.where(valid_disparity(pred_t), pred_t, 0.0).astype(np.float64)
    g = gt_t.astype(np.float64)

    def stats(m: np.ndarray) -> dict[str, float]:
        dd = np.abs(a[m] - d[m])
        de = np.abs(a[m] - g[m]) - np.abs(d[m] - g[m])
        return _temporal_stats(dd, de, held[m])

    out = {"all": stats(valid)}
    if occ is not None:
        occ = _check_map("temporal_metrics occ", occ, gt_t.shape).astype(bool)
        out["occ"] = stats(valid & occ)
    return out


def self_consistency(
    pred_t: np.ndarray,
    pred_next: np.ndarray,
    T_world_cam_t: np.ndarray,
    T_world_cam_next: np.ndarray,
    calib: StereoCalibration,
    max_disp: float | None = None,
) -> dict[str, float]:
    """``|Δd|`` without ground truth: the alignment uses the *predicted* disparity of frame ``t``,
    over the pixels both predictions hold (no reference defines it; holes are left out, as there
    is no truth to score them against).

    Args:
        pred_t, pred_next: ``[H, W]`` predicted disparity of ``t`` and ``t+1``, px.
        T_world_cam_t, T_world_cam_next: ``[4, 4]`` camera-to-world poses.
        calib: intrinsics and baseline.
        max_disp: optional exclusive upper bound on ``pred_t``, px.
    Returns:
        ``{"abs_dd" (px), "abs_dd_gt1", "abs_dd_gt3" (%), "n_valid"}``.
    """
    pred_t = _check_map("self_consistency pred_t", pred_t)
    _check_map("self_consistency pred_next", pred_next, pred_t.shape)
    aligned, valid = align_next_to_current(
        pred_next, T_world_cam_t, T_world_cam_next, calib, gt_disp_t=pred_t, max_disp=max_disp, lift_holes=False
    )
    dd = np.abs(aligned[valid].astype(np.float64) - pred_t[valid].astype(np.float64))
    n = int(dd.size)
    return {"abs_dd": _mean(dd), "abs_dd_gt1": _pct(dd > 1.0, n), "abs_dd_gt3": _pct(dd > 3.0, n), "n_valid": n}


def ground_truth_consistency(
    gt_t: np.ndarray,
    gt_next: np.ndarray,
    T_world_cam_t: np.ndarray,
    T_world_cam_next: np.ndarray,
    calib: StereoCalibration,
    flow_t_to_next: np.ndarray | None = None,
    flow_valid: np.ndarray | None = None,
    max_disp: float | None = None,
) -> dict[str, float]:
    """``|Δd|`` of the ground truth itself: frame ``t+1``'s aligned to frame ``t`` as
    :func:`temporal_metrics` aligns a prediction (with the flow when given, else by the static-scene
    projection of ``gt_t``), against ``gt_t``, over the pixels where both hold ground truth (a tap
    on a pixel of ``t+1`` without ground truth leaves its sample out). Poses that fit the ground
    truth give a median of about 0 (bilinear sampling is exact on smooth surfaces, and errs only
    at depth edges, which the mean feels); wrong ones (world-to-camera, other axes) move every pixel.

    Args:
        gt_t, gt_next: ``[H, W]`` ground-truth disparity of ``t`` and ``t+1``, px (0 = none).
        T_world_cam_t, T_world_cam_next: ``[4, 4]`` camera-to-world poses.
        calib: intrinsics and baseline.
        flow_t_to_next, flow_valid: optional ground-truth flow ``[H, W, 2]`` and its validity.
        max_disp: optional exclusive upper bound on valid ``gt_t``, px.
    Returns:
        ``{"median_abs_dd" (px), "abs_dd" (px, the mean), "n_valid"}``; NaN without a valid pixel.
    """
    gt_t = _check_map("ground_truth_consistency gt_t", gt_t)
    _check_map("ground_truth_consistency gt_next", gt_next, gt_t.shape)
    aligned, valid, _ = _align(gt_next, T_world_cam_t, T_world_cam_next, calib, gt_disp_t=gt_t,
                               flow_t_to_next=flow_t_to_next, flow_valid=flow_valid, max_disp=max_disp,
                               lift_holes=False)
    dd = np.abs(aligned[valid].astype(np.float64) - gt_t[valid].astype(np.float64))
    return {"median_abs_dd": float(np.median(dd)) if dd.size else float("nan"), "abs_dd": _mean(dd),
            "n_valid": int(dd.size)}


def _check_stats(stats: Sequence[Mapping[str, float]]) -> None:
    """Refuse entries :func:`aggregate` cannot pool: a mapping of regions (what :func:`region_metrics`
    and :func:`temporal_metrics` return, whose pooling would find no ``n_valid`` and give NaN as if no
    pixel were valid), or another mapping without ``n_valid``.

    Raises:
        ValueError: e.g. ``"aggregate: entry 0 holds region dicts ('all', 'noc', 'occ'), as region_metrics
            and temporal_metrics return; pass one region's, e.g. aggregate([f['all'] for f in frames])"``.
    """
    for i, s in enumerate(stats):
        if not isinstance(s, Mapping):
            raise ValueError(f"aggregate: entry {i} is a {type(s).__name__}, not a dict of statistics")
        regions = tuple(k for k, v in s.items() if isinstance(v, Mapping))
        if regions:
            raise ValueError(f"aggregate: entry {i} holds region dicts {regions}, as region_metrics and "
                             f"temporal_metrics return; pass one region's, e.g. "
                             f"aggregate([f[{regions[0]!r}] for f in frames])")
        if "n_valid" not in s:
            raise ValueError(f"aggregate: entry {i} has no 'n_valid' (its keys: {', '.join(map(str, s))}); pass "
                             "dicts as disparity_metrics, temporal_metrics (one region) or self_consistency return")


def aggregate(
    stats: Sequence[Mapping[str, float]],
    kind: Literal["disparity", "temporal"] = "disparity",
) -> dict[str, float]:
    """Pool per-frame (or per-pair) statistics over a sequence.

    Rule (SPEC sections 4 and 9): for ``kind="disparity"`` the ``epe`` is the
    mean of the per-frame means over frames with at least one valid pixel, and
    every other quantity is pixel-weighted (``Σ value·n / Σ n``); for
    ``kind="temporal"`` every quantity is pixel-weighted, i.e. the mean over all
    valid pixels of all pairs. ``n_valid`` is summed; ``n_frames`` counts the
    entries with valid pixels.

    Args:
        stats: dicts as returned by :func:`disparity_metrics` (one region),
            :func:`temporal_metrics` (one region) or :func:`self_consistency`, each with its
            ``n_valid``; the region dicts of :func:`region_metrics` and :func:`temporal_metrics`
            (``{"all": {...}, ...}``) are refused: pass one region's, ``[f["all"] for f in frames]``.
    Returns:
        a dict with the same keys, plus ``n_frames``; NaN where nothing was valid.
    Raises:
        ValueError: an unknown ``kind``; an entry of region dicts, or without ``n_valid``.
    """
    if kind not in ("disparity", "temporal"):
        raise ValueError(f"aggregate: kind must be 'disparity' or 'temporal', got {kind!r}")
    stats = list(stats)  # read twice below
    _check_stats(stats)
    used = [s for s in stats if int(s["n_valid"]) > 0]
    keys: list[str] = []
    for s in stats:
        keys.extend(k for k in s if k != "n_valid" and k not in keys)
    n_total = sum(int(s["n_valid"]) for s in used)
    out: dict[str, float] = {}
    for k in keys:
        if not used:
            out[k] = float("nan")
        elif kind == "disparity" and k == "epe":
            out[k] = float(np.mean([float(s[k]) for s in used]))
        else:
            out[k] = float(sum(float(s[k]) * int(s["n_valid"]) for s in used) / n_total)
    out["n_valid"] = n_total
    out["n_frames"] = len(used)
    return out
