"""``mmv compare --reference``: a calibration beside a published X in any file mmv reads a pose
from (issue 23), with the same errors as beside the simulator's truth.json."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from mmv.cli import main
from mmv.cli.main import all_commands
from mmv.errors import InputError
from mmv.formats import importer
from mmv.formats.importer import read_reference
from mmv.formats.truth import load_truth

DATA = Path(__file__).resolve().parents[2] / "data" / "regression"
CALIBRATION = DATA / "reference" / "bm.json"
TRUTH = DATA / "truth.json"
EXACT = 1e-9  # mm, and rotation matrix entries: the numbers are written with repr's digits
MM = {"m": 1000.0, "mm": 1.0}


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def X_true() -> np.ndarray:
    return load_truth(TRUTH).X


def _visp(path: Path, X, units: str) -> Path:
    data = [[float(v)] for v in [*(X[:3, 3] / MM[units]),
                                 *Rotation.from_matrix(X[:3, :3]).as_rotvec()]]
    path.write_text(yaml.safe_dump({"rows": 6, "cols": 1, "data": data}))
    return path


def _visp_opencv(path: Path, X, units: str) -> Path:
    """As ViSP's own vpPoseVector::saveYAML writes eMc: OpenCV's %YAML:1.0 line first."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("rows", 6)
    fs.write("cols", 1)
    fs.startWriteStruct("data", cv2.FileNode_SEQ)
    for v in [*(X[:3, 3] / MM[units]), *Rotation.from_matrix(X[:3, :3]).as_rotvec()]:
        fs.startWriteStruct("", cv2.FileNode_SEQ | cv2.FileNode_FLOW)
        fs.write("", float(v))
        fs.endWriteStruct()
    fs.endWriteStruct()
    fs.release()
    return path


def _matrix_text(path: Path, X, units: str, layout: str = "row-major",
                 sep: str = " ") -> Path:
    M = X.copy()
    M[:3, 3] /= MM[units]
    if layout == "column-major":
        M = M.T
    path.write_text("# T_end_cam\n" + "\n".join(sep.join(repr(float(v)) for v in row)
                                                 for row in M) + "\n")
    return path


def _matrix_csv_line(path: Path, X, units: str) -> Path:
    M = X.copy()
    M[:3, 3] /= MM[units]
    path.write_text(",".join(repr(float(v)) for v in M.ravel()) + "\n")
    return path


def _json_rt(path: Path, X, units: str) -> Path:
    path.write_text(json.dumps({"R": X[:3, :3].tolist(), "t": (X[:3, 3] / MM[units]).tolist()}))
    return path


def _json_rt_mm(path: Path, X, units: str) -> Path:
    path.write_text(json.dumps({"R": X[:3, :3].tolist(), "t_mm": X[:3, 3].tolist()}))
    return path


def _mmv_calibration(path: Path, X, units: str) -> Path:
    raw = json.loads(CALIBRATION.read_text())
    raw["hand_eye"] = {"R": X[:3, :3].tolist(), "t_mm": X[:3, 3].tolist()}
    path.write_text(json.dumps(raw))
    return path


def _mmv_truth(path: Path, X, units: str) -> Path:
    path.write_text(TRUTH.read_text())
    return path


WRITERS = {"visp.yaml": _visp, "eMc.yaml": _visp_opencv, "X.txt": _matrix_text,
           "X.csv": _matrix_csv_line, "X.json": _json_rt, "X_mm.json": _json_rt_mm,
           "calibration.json": _mmv_calibration, "truth.json": _mmv_truth}


def _error(output: str) -> dict:
    return json.loads(output)["error"]


@pytest.mark.parametrize("units", ["m", "mm"])
@pytest.mark.parametrize("name", list(WRITERS))
def test_a_reference_in_any_format_gives_the_truths_errors(tmp_path, X_true, name, units):
    reference = WRITERS[name](tmp_path / name, X_true, units)
    r = _run("compare", CALIBRATION, "--reference", reference, "--units", units, "--json")
    assert r.exit_code == 0, r.output
    record = json.loads(r.stdout)
    assert record["reference_file"] == str(reference) and "truth" not in record
    np.testing.assert_allclose(record["reference"]["t_mm"], X_true[:3, 3], atol=EXACT, rtol=0)
    np.testing.assert_allclose(record["reference"]["R"], X_true[:3, :3], atol=EXACT, rtol=0)
    truth = _run("compare", CALIBRATION, TRUTH, "--json")
    assert truth.exit_code == 0, truth.output
    expected, got = _error(truth.stdout), record["error"]
    assert abs(got["rotation_deg"] - expected["rotation_deg"]) < 1e-9
    np.testing.assert_allclose(got["translation_mm_xyz"], expected["translation_mm_xyz"],
                               atol=EXACT, rtol=0)


def test_the_text_names_the_reference(tmp_path, X_true):
    reference = _visp_opencv(tmp_path / "eMc.yaml", X_true, "m")
    r = _run("compare", CALIBRATION, "--reference", reference)
    assert r.exit_code == 0, r.output
    assert f"Reference (a ViSP vpPoseVector, {reference}):" in r.output
    # The reference is the truth's X: the same errors as against truth.json.
    by_truth = _run("compare", CALIBRATION, TRUTH).output
    (error,) = [line for line in by_truth.splitlines() if line.startswith("Error: rotation")]
    assert error in r.output
    assert "Truth:" not in r.output


def test_a_column_major_matrix(tmp_path, X_true):
    reference = _matrix_text(tmp_path / "X.txt", X_true, "m", "column-major", sep=", ")
    r = _run("compare", CALIBRATION, "--reference", reference)
    assert r.exit_code == 2 and "this looks column-major: try --pose-layout column-major" \
        in r.output, r.output
    ref = read_reference(reference, "m", "column-major")
    np.testing.assert_allclose(ref.X, X_true, atol=EXACT, rtol=0)
    r = _run("compare", CALIBRATION, "--reference", reference, "--pose-layout", "column-major")
    assert r.exit_code == 0, r.output


def test_a_json_r_given_by_columns(tmp_path, X_true):
    path = tmp_path / "X.json"
    path.write_text(json.dumps({"R": X_true[:3, :3].T.tolist(),
                                "t": (X_true[:3, 3] / 1000.0).tolist()}))
    np.testing.assert_allclose(read_reference(path, "m", "column-major").X, X_true,
                               atol=EXACT, rtol=0)


def test_rounding_is_projected_and_noted(tmp_path, X_true):
    M = X_true.copy()
    M[:3, 3] /= 1000.0
    path = tmp_path / "X.txt"
    path.write_text("\n".join(" ".join(f"{v:.6f}" for v in row) for row in M))
    r = _run("compare", CALIBRATION, "--reference", path)
    assert r.exit_code == 0, r.output
    assert "Note: X.txt: 4x4: R: off orthonormal by" in r.output


def test_an_eye_to_hand_reference_is_refused_for_an_eye_in_hand_calibration(tmp_path):
    raw = json.loads(CALIBRATION.read_text())
    raw["setup"] = "eye_to_hand"
    raw["hand_eye"].update(parent="base", child="camera")
    path = tmp_path / "e2h.json"
    path.write_text(json.dumps(raw))
    r = _run("compare", CALIBRATION, "--reference", path)
    assert r.exit_code == 2, r.output
    assert f"--reference {path}: an eye_to_hand calibration (X = T_base_cam), but " \
           f"{CALIBRATION} is eye_in_hand (X = T_end_cam)" in r.output


@pytest.mark.parametrize("content, message", [
    ("1 0 0 0\n0 1 0 0\n0 0 1 0\n", "a 4x4 matrix as text holds 16 numbers, this 12 cells"),
    ("a b c\n", "not a reference mmv reads"),
    ("", "the reference file is empty"),
    ('{"R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}', "t: give t (in --units) or t_mm (in mm), one"),
    ('{"t": [0, 0, 0]}', "R: missing"),
    ('{"format": "mmv-dataset/1"}', "format: 'mmv-dataset/1' is neither an mmv calibration nor"),
    ('{"format": "mmv-calibration/3"}', "unknown version 'mmv-calibration/3'"),
    ("[1, 2]", "the top level must be an object"),
    ("rows: 6\ncols: 1\n", "data: missing"),
    ("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 inf", "the 4x4's numbers must be finite"),
])
def test_what_is_not_a_reference_is_named(tmp_path, content, message):
    path = tmp_path / "ref.txt"
    path.write_text(content)
    r = _run("compare", CALIBRATION, "--reference", path)
    assert r.exit_code == 2, r.output
    assert "ref.txt" in r.output and message in r.output, r.output
    assert "Traceback" not in r.output
    with pytest.raises(InputError, match="ref.txt"):
        read_reference(path)


def test_a_missing_reference_and_a_folder_are_named(tmp_path):
    with pytest.raises(InputError, match="missing.txt: reference file not found"):
        read_reference(tmp_path / "missing.txt")
    with pytest.raises(InputError, match="is not a regular file"):
        read_reference(tmp_path)


def test_a_vpposevector_has_no_layout(tmp_path, X_true):
    path = _visp(tmp_path / "eMc.yaml", X_true, "m")
    with pytest.raises(InputError, match="--pose-layout column-major: .*eMc.yaml is a YAML file"):
        read_reference(path, "m", "column-major")


@pytest.mark.parametrize("args, message", [
    ([str(TRUTH), "--reference", str(TRUTH)], "give TRUTH (a simulator's truth.json) or "
                                              "--reference FILE (one)"),
    ([], "give TRUTH (a simulator's truth.json) or --reference FILE (one)"),
    ([str(TRUTH), "--units", "mm"], "--units and --pose-layout are for --reference FILE"),
    ([str(TRUTH), "--pose-layout", "column-major"],
     "--units and --pose-layout are for --reference FILE"),
])
def test_truth_or_reference(args, message):
    r = _run("compare", CALIBRATION, *args)
    assert r.exit_code == 2 and message in r.output, r.output


def test_the_cli_choices_are_the_readers():
    choices = {p.name: tuple(p.type.choices) for p in all_commands()["compare"].params
               if hasattr(p.type, "choices")}
    assert choices["pose_layout"] == importer.POSE_LAYOUTS
    assert choices["units"] == tuple(importer.LENGTH_UNITS_MM)


def test_a_truth_with_only_what_the_contract_promises_is_read(tmp_path):
    truth = json.loads((DATA / "truth.json").read_text())
    bare = tmp_path / "truth.json"
    bare.write_text(json.dumps({"hand_eye": truth["hand_eye"]}))
    np.testing.assert_allclose(load_truth(bare).X, load_truth(DATA / "truth.json").X,
                               atol=1e-12)
    wrong = tmp_path / "other.json"
    wrong.write_text(json.dumps({"format": "mmv-calibration/1", "hand_eye": truth["hand_eye"]}))
    with pytest.raises(InputError, match="format"):
        load_truth(wrong)
