"""The measurement file ``measurement.json`` (``mmv-measurement/1``, exactly as
docs/formats.md names its fields) and the point cloud ``--ply`` writes beside it."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from mmv.calibration.measurement import CHECK_RATIO_LIMIT
from mmv.errors import GeometryError, InputError, OutputError
from mmv.measure import MeasureRun, TripleResult
from mmv.optional import load_open3d
from mmv.scene import ScenePoints

MEASUREMENT_FORMAT = "mmv-measurement/1"


def _floats(a: ArrayLike) -> list | float | None:
    """Nested lists of floats for JSON, NaN as null (the writer refuses NaN)."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0:
        return None if np.isnan(arr) else float(arr)
    return [_floats(v) for v in arr]


def scene_json(sp: ScenePoints) -> tuple[list[dict], dict]:
    """A group's ``scene_points`` (docs/formats.md, "Measuring a scene") and ``scene``, what
    was found, matched and dropped on the way to them."""
    sigma = sp.sigma_mm
    points = [{"xyz_mm": _floats(p), "sigma_mm": _floats(s), "pixel": _floats(q),
               "views": int(v)}
              for p, s, q, v in zip(sp.xyz_mm, sigma, sp.pixel, sp.views)]
    stats: dict = {"features": list(sp.features), "matched": sp.matched,
             "refused_third_view": sp.refused_third_view, "two_view_only": sp.two_view_only,
             "dropped_reprojection": sp.dropped_reprojection,
             "dropped_depth_sigma": sp.dropped_sigma, "points": len(points),
             "feature_sigma_px": _floats(sp.feature_sigma_px),
             "depth_sigma_median_mm": _floats(np.median(sp.depth_sigma_mm))
             if len(points) else None,
             "seconds": round(sp.seconds, 6), "failure": sp.failure}
    if sp.shape is not None:
        stats["planes"] = [{"normal": _floats(pl.normal), "point_mm": _floats(pl.point_mm),
                            "inliers": pl.inliers, "D_max_mm": pl.D_max_mm,
                            "D_mean_mm": pl.D_mean_mm} for pl in sp.shape.planes]
        stats["statistical_outliers"] = sp.shape.statistical_outliers
    elif sp.shape_note:
        stats["planes_note"] = sp.shape_note
    return points, stats


def _triple_json(t: TripleResult) -> dict:
    out: dict = {"index": t.index}
    m = t.measurement
    if m is None:
        out.update(points_mm=None, metrics=None)
    else:
        bm, rp = m.metrics, m.ransac
        out["points_mm"] = _floats(m.points_base_mm)
        out["ids"] = None if m.ids is None else [int(i) for i in m.ids]
        out["metrics"] = {"M_max_mm": bm.M_max_mm, "M_mean_mm": bm.M_mean_mm,
                          "D_max_mm": bm.D_max_mm, "D_mean_mm": bm.D_mean_mm}
        out["reprojection_rms_px"] = _floats(m.reprojection_rms_px)
        out["max_ray_angle_deg"] = _floats(m.max_ray_angle_deg)
        out["M_mm"] = _floats(bm.M_mm)
        out["plane_distance_mm"] = _floats(bm.plane_distance_mm)
        out["plane"] = {"fit": "tls", "normal": _floats(bm.plane_normal),
                        "point_mm": _floats(bm.plane_point_mm)}
        out["ransac_plane"] = {
            "D_max_mm": rp.D_max_mm, "D_mean_mm": rp.D_mean_mm,
            "threshold_mm": rp.threshold_mm, "n_inliers": rp.n_inliers,
            "inliers": [bool(v) for v in rp.inliers], "normal": _floats(rp.normal),
            "point_mm": _floats(rp.point_mm), "angle_to_tls_deg": rp.angle_to_tls_deg}
        if m.uncertainty is not None:
            u = m.uncertainty
            out["uncertainty"] = {
                "sources": list(u.sources), "corner_sigma_px": u.corner_sigma_px,
                **({} if u.robot_sigma is None else {"robot_sigma": {
                    "rotation_deg": u.robot_sigma[0], "translation_mm": u.robot_sigma[1]}}),
                "sigma_axes_mm": [_floats(a) for a in u.sigma_axes_mm],
                "covariance_mm2": [_floats(c) for c in u.covariance_mm2]}
        if m.check is not None:
            c = m.check
            out["calibration_check"] = {
                "fits": c.fits, "edge_ratio": c.ratio, "edges": c.edges,
                "reprojection_ratio": c.reprojection_ratio, "limit": CHECK_RATIO_LIMIT,
                "p_value": c.p_value,
                "board_rms_mm": c.board_rms_mm}
    out["views_used"] = list(t.views_used)
    out["stations"] = [{"where": w, "board_found": not f, **({"failure": f} if f else {})}
                       for w, f in zip(t.stations, t.station_failures)]
    out["failure"] = t.failure
    return out


def measurement_json(run: MeasureRun) -> dict:
    """The ``mmv-measurement/1`` record of a run (docs/formats.md), with the added fields.

    Beside the required ``points_mm`` and ``metrics`` each triple carries the per-corner
    ``reprojection_rms_px``, ``max_ray_angle_deg`` and ``M_mm``, the TLS ``plane``, the
    ``ransac_plane`` with its own D, the stations and a ``failure`` ("" when measured; a failed
    triple has ``points_mm`` and ``metrics`` null so the list keeps the dataset's order), its
    ``calibration_check`` (:func:`check_triple`); beside the triples, ``warnings`` and, for a
    symmetric board, where its corner order came from (``board.corner_order_from``). With
    ``--scene`` each triple also has ``scene_points`` and ``scene`` (:func:`scene_json`).
    """
    cal = run.calibration
    triples = [_triple_json(t) for t in run.triples]
    out = {
        "format": MEASUREMENT_FORMAT,
        "frame": run.frame,
        "calibration": {"path": str(cal.path), "method": cal.method},
        "board": {"inner_corners": list(run.board.inner_corners),
                  "square_mm": run.board.square_mm,
                  **({"corner_order_from": run.order_from} if run.order_from else {})},
        "warnings": list(run.warnings),
        "triples": triples,
        "timings_s": {k: round(v, 6) for k, v in run.timings.steps.items()},
    }
    for triple, sp in zip(triples, run.scenes):
        triple["scene_points"], triple["scene"] = scene_json(sp)
    for triple, ruler in zip(triples, run.rulers):
        triple["pixels"] = [{"pixel": list(p.pixel), "xyz_mm": _floats(p.xyz_mm),
                             "sigma_mm": _floats(p.sigma_mm),
                             "views": int(sum(np.all(np.isfinite(q)) for q in p.q_px)),
                             "failure": p.failure} for p in ruler.points]
        triple["distances"] = [{"from": i, "to": j, "mm": _floats(d), "sigma_mm": _floats(s)}
                               for i, j, d, s in ruler.distances]
    return out


def check_ply_name(path: Path) -> None:
    """InputError unless ``path`` names a PLY file (checked before any work is done)."""
    if Path(path).suffix.lower() != ".ply":
        raise InputError(f"{path}: --ply: the file name must end in .ply")


def ply_bytes(run: MeasureRun) -> tuple[bytes, int]:
    """The measured corners of every triple as one PLY point cloud, written by Open3D, and
    the number of points.

    Open3D writes only to a file name, so it writes into a private temporary folder, and the
    caller writes the bytes where they belong (:func:`mmv.formats.files.write_bytes_atomic`): a full
    disk is then one error, never a 0-byte cloud reported as written.
    """
    o3d = load_open3d("--ply")
    if run.scenes:
        return _scene_ply(o3d, run.scenes)
    points = [t.measurement.points_base_mm for t in run.triples if t.measurement is not None]
    if not points:
        raise GeometryError("no triple was measured, so there is no point to write")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(points)))
    return _written(lambda path: o3d.io.write_point_cloud(path, cloud)), len(cloud.points)


def _written(write) -> bytes:
    """The bytes Open3D's ``write(path)`` puts in a file of a private temporary folder."""
    with tempfile.TemporaryDirectory(prefix="mmv-ply-") as folder:
        tmp = os.path.join(folder, "points.ply")
        if not write(tmp) or not os.path.getsize(tmp):
            raise OutputError("Open3D could not write the point cloud")
        with open(tmp, "rb") as f:
            return f.read()


def _scene_ply(o3d, scenes) -> tuple[bytes, int]:
    """Every group's scene points, base frame, mm: with their colour (grey where the images
    have none) and their 1 sigma per base axis (``sigma_x``, ``sigma_y``, ``sigma_z``), and
    the group they came from (``group``)."""
    xyz = [sp.xyz_mm for sp in scenes if len(sp.xyz_mm)]
    if not xyz:
        raise GeometryError("no scene point was measured, so there is no point to write")
    colour = np.concatenate([sp.colour if sp.colour is not None else
                             np.full((len(sp.xyz_mm), 3), 160, np.uint8)
                             for sp in scenes if len(sp.xyz_mm)])
    sigma = np.concatenate([sp.sigma_mm for sp in scenes if len(sp.xyz_mm)])
    group = np.concatenate([np.full(len(sp.xyz_mm), sp.index, np.int32)
                            for sp in scenes if len(sp.xyz_mm)])
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(np.concatenate(xyz))
    cloud.point.colors = o3d.core.Tensor(colour)
    for k, axis in enumerate("xyz"):
        cloud.point[f"sigma_{axis}"] = o3d.core.Tensor(sigma[:, k:k + 1].astype(np.float32))
    cloud.point["group"] = o3d.core.Tensor(group[:, None])
    if all(sp.shape is not None for sp in scenes if len(sp.xyz_mm)):
        cloud.point.normals = o3d.core.Tensor(np.concatenate(
            [sp.shape.normals for sp in scenes if len(sp.xyz_mm)]).astype(np.float32))
    return _written(lambda path: o3d.t.io.write_point_cloud(path, cloud)), len(colour)
