"""The real-set benchmark on a synthetic folder in ViSP's layout (no real data needed)."""

import contextlib
import io
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from mmv.calibration.geometry import homogeneous, invert, matrix_from_rotvec
from mmv.errors import GeometryError, InputError
from mmv.eval import bench_real
from mmv.eval.bench_real import dataset_from_visp, read_visp_camera
from mmv.formats.dataset import load_dataset
from mmv.sim.world import Scene, SimConfig

K = ((605.0, 0.0, 325.5), (0.0, 604.5, 244.9), (0.0, 0.0, 1.0))
X_TRUE = homogeneous(matrix_from_rotvec([0.05, -0.1, 1.6]), np.array([-36.0, -58.0, 30.0]))
# (tilt about x, tilt about y, roll) in deg, and distance in mm: an arm's views of the board,
# rolled by less than 45 deg so that mmv's current corner order holds on them.
VIEWS = ((0.0, 0.0, 0.0, 520.0), (22.0, 0.0, 12.0, 560.0), (-20.0, 8.0, -15.0, 580.0),
         (5.0, 24.0, 20.0, 600.0), (-6.0, -22.0, -8.0, 560.0))

# The rendered corners carry the simulator's blur and grey noise, and the poses are written to
# full precision: OpenCV's Park and Tsai land within these of the truth on five views.
ROTATION_TOL_DEG = 0.1
TRANSLATION_TOL_MM = 1.0
CAMERA_XML = """<?xml version="1.0"?>
<root>
  <camera>
    <name>Camera</name>
    <image_width>640</image_width>
    <image_height>480</image_height>
    <model>
      <type>perspectiveProjWithDistortion</type>
      <px>{px}</px>
      <py>{py}</py>
      <u0>{u0}</u0>
      <v0>{v0}</v0>
      <kud>-0</kud>
      <kdu>0</kdu>
    </model>
  </camera>
</root>
"""


def _rot(axis: int, deg: float) -> np.ndarray:
    v = np.zeros(3)
    v[axis] = np.radians(deg)
    return matrix_from_rotvec(v)


def write_pose(path: Path, T_base_end: np.ndarray) -> None:
    """A ViSP vpPoseVector YAML file: tx ty tz [m], theta-u [rad]."""
    from scipy.spatial.transform import Rotation

    v = list(T_base_end[:3, 3] / 1000.0) + list(Rotation.from_matrix(T_base_end[:3, :3])
                                               .as_rotvec())
    path.write_text("rows: 6\ncols: 1\ndata: \n" + "".join(f"  - [{x:.17g}]\n" for x in v))


@pytest.fixture(scope="module")
def visp_folder(tmp_path_factory) -> tuple[Path, list[np.ndarray]]:
    """Five rendered 640x480 views of a 9x6, 26.2 mm board with their end poses."""
    folder = tmp_path_factory.mktemp("visp")
    config = SimConfig(image_size=(640, 480), K=K, dist=(0.0,) * 5, inner_corners=(9, 6),
                       square_mm=26.2, image_noise=1.0, blur_px=0.7,
                       hand_eye=tuple(map(tuple, X_TRUE)))
    scene = Scene(config)
    centre = np.array([4 * 26.2, 2.5 * 26.2, 0.0])
    rng = np.random.default_rng(3)
    poses = []
    for n, (tx, ty, roll, d) in enumerate(VIEWS, 1):
        R = _rot(2, roll) @ _rot(0, tx) @ _rot(1, ty)
        T_cam_board = homogeneous(R, np.array([0.0, 0.0, d]) - R @ centre)
        assert scene.visible_pose(T_cam_board)
        T_base_end = scene.T_base_board @ invert(T_cam_board) @ invert(X_TRUE)
        write_pose(folder / f"pose_fPe_{n}.yaml", T_base_end)
        cv2.imwrite(str(folder / f"image-{n}.png"), scene.render_pose(T_cam_board, rng))
        poses.append(T_base_end)
    (folder / "camera.xml").write_text(CAMERA_XML.format(px=K[0][0], py=K[1][1], u0=K[0][2],
                                                         v0=K[1][2]))
    return folder, poses


def test_dataset_from_visp_round_trips_poses_and_intrinsics(visp_folder, tmp_path):
    folder, poses = visp_folder
    dataset = load_dataset(dataset_from_visp(folder, tmp_path / "ds"))
    (group,) = dataset.groups
    assert [s.image.name for s in group] == [f"image-{n}.png" for n in range(1, 6)]
    for s, T in zip(group, poses):
        np.testing.assert_allclose(s.T_base_end, T, atol=1e-9)
    np.testing.assert_allclose(dataset.camera.K, np.array(K), atol=1e-12)
    np.testing.assert_array_equal(dataset.camera.dist, np.zeros(5))
    assert dataset.camera.image_size == (640, 480)
    assert dataset.board.inner_corners == (9, 6) and dataset.board.square_mm == 26.2
    assert dataset.precision_deg == 0.05


@pytest.fixture(scope="module")
def report(visp_folder) -> dict:
    """The benchmark's JSON on the synthetic folder, with its truth as the reference."""
    folder, _ = visp_folder
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert bench_real.main(["--real", str(folder), "--json"], reference=X_TRUE) == 0
    return json.loads(buffer.getvalue())


def test_bench_reports_small_errors_against_the_synthetic_truth(report):
    assert [d["detector"] for d in report["opencv_detections"]] == ["classic"] * 5
    rows = {(r["method"], r["detector"]): r for r in report["rows"]}
    assert len(rows) == 2 * len(bench_real.METHODS) + 2 * len(bench_real.CV_HAND_EYE)
    for method in bench_real.CV_HAND_EYE:
        # OpenCV's own corners through mmv's order, PnP and adapter: the direct call's X.
        row = rows[(method, "cv-corners")]
        assert row["vs_opencv_deg"] < 1e-4 and row["vs_opencv_mm"] < 1e-3, row
    for method in ("park", "tsai"):
        direct = rows[(method, "opencv")]
        assert direct["images_used"] == 5
        assert direct["rotation_deg"] < ROTATION_TOL_DEG
        assert direct["translation_mm"] < TRANSLATION_TOL_MM
        for detector in bench_real.DETECTORS:
            # Both near the truth, so near each other; the corners (detector, sub-pixel
            # refinement) differ between them, the solver does not.
            row = rows[(method, detector)]
            assert row["rotation_deg"] < ROTATION_TOL_DEG, row
            assert row["vs_opencv_deg"] < 2 * ROTATION_TOL_DEG, row
            assert row["vs_opencv_mm"] < 2 * TRANSLATION_TOL_MM, row
    for detector in bench_real.DETECTORS:
        refine = rows[("refine", detector)]
        assert refine["images_used"] == 5
        assert refine["rotation_deg"] < ROTATION_TOL_DEG
        assert refine["translation_mm"] < TRANSLATION_TOL_MM


def test_a_failing_method_is_a_row_not_a_crash(visp_folder, monkeypatch, capsys):
    def fail(*args, **kwargs):
        raise GeometryError("park needs motions, got none")

    monkeypatch.setattr(bench_real, "calibrate_dataset", fail)
    folder, _ = visp_folder
    assert bench_real.main(["--real", str(folder), "--methods", "park", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [(r["detector"], r["rotation_deg"], r["note"]) for r in rows[:2]] == [
        (d, None, "failed: park needs motions, got none") for d in bench_real.DETECTORS]


def test_bench_prints_a_table(visp_folder, capsys):
    folder, _ = visp_folder
    assert bench_real.main(["--real", str(folder), "--methods", "park"], reference=X_TRUE) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "the given reference X" in lines[0]
    assert [line.split()[:3] for line in lines[2:]] == [
        ["park", "sb", "5/5"], ["park", "classic", "5/5"], ["park", "cv-corners", "5/5"],
        ["tsai", "opencv", "5/5"],
        ["park", "opencv", "5/5"], ["horaud", "opencv", "5/5"], ["andreff", "opencv", "5/5"],
        ["daniilidis", "opencv", "5/5"]]


def test_unknown_method_exits_2(visp_folder, capsys):
    folder, _ = visp_folder
    assert bench_real.main(["--real", str(folder), "--methods", "park,nope"]) == 2
    assert "--methods: unknown nope" in capsys.readouterr().err


def test_missing_folder_exits_2_with_one_line(tmp_path, capsys):
    assert bench_real.main(["--real", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ViSP data folder not found" in err


@pytest.mark.parametrize("text, match", [
    ("<root><camera>", "not an XML file"),
    ("<root/>", "camera: missing"),
    ("<root><camera><model><type>fisheye</type></model></camera></root>",
     "no perspectiveProj model"),
    ("<root><camera><image_width>640</image_width><image_height>480</image_height><model>"
     "<type>perspectiveProjWithoutDistortion</type><px>600</px><py>x</py><u0>1</u0><v0>1</v0>"
     "</model></camera></root>", r"camera.model.py: must be a number"),
    ("<root><camera><image_width>640</image_width><image_height>480</image_height><model>"
     "<type>perspectiveProjWithoutDistortion</type><px>nan</px><py>1</py><u0>1</u0><v0>1</v0>"
     "</model></camera></root>", r"camera.model.px: must be finite"),
])
def test_camera_reader_refuses_bad_files(tmp_path, text, match):
    p = tmp_path / "camera.xml"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        read_visp_camera(p)


def test_camera_reader_names_a_missing_file(tmp_path):
    with pytest.raises(InputError, match="camera.xml: cannot read"):
        read_visp_camera(tmp_path / "camera.xml")


def test_camera_reader_takes_kud_as_k1(tmp_path):
    p = tmp_path / "camera.xml"
    p.write_text(CAMERA_XML.format(px=600, py=601, u0=320, v0=240).replace(
        "<kud>-0</kud>", "<kud>-0.12</kud>"))
    camera = read_visp_camera(p)
    np.testing.assert_array_equal(camera.dist, [-0.12, 0, 0, 0, 0])
    np.testing.assert_array_equal(camera.K, [[600, 0, 320], [0, 601, 240], [0, 0, 1]])


def test_import_real_imports_and_calibrates_a_visp_folder(visp_folder, tmp_path, capsys):
    from mmv.eval import import_real

    folder, _ = visp_folder
    assert import_real.main(["--real", str(folder), "--method", "park", "--out",
                             str(tmp_path)], reference=X_TRUE) == 0
    out = capsys.readouterr().out
    assert "$ mmv import" in out and "--pose-format visp" in out
    rot, tra = re.search(r"difference: rotation (\S+) deg, translation (\S+) mm", out).groups()
    assert float(rot) < ROTATION_TOL_DEG and float(tra) < TRANSLATION_TOL_MM
    # The intrinsics went through an OpenCV file of camera.xml's values.
    fs = cv2.FileStorage(str(tmp_path / "camera.yaml"), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), np.array(K))


def test_import_real_names_a_missing_folder(tmp_path, capsys):
    from mmv.eval import import_real

    assert import_real.main(["--real", str(tmp_path / "nowhere")]) == 2
    assert "ViSP data folder not found" in capsys.readouterr().err
