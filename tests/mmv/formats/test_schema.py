"""The JSON Schemas of docs/schema/ hold for every stored dataset and every file mmv writes, and
refuse what the readers refuse (issue 12, part 2 of the contract)."""

import copy
import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from click.testing import CliRunner
from referencing import Registry, Resource

from mmv.calibration.boards import ARUCO_DICTIONARIES
from mmv.calibration.camera import DIST_LENGTHS
from mmv.calibration.methods import METHOD_NAMES as METHODS
from mmv.cli import main
from mmv.errors import InputError
from mmv.formats.calibration_file import load_calibration
from mmv.formats.dataset import load_dataset
from mmv.formats.setups import SETUPS

ROOT = Path(__file__).resolve().parents[3]
SCHEMAS = ROOT / "docs" / "schema"
DATA = ROOT / "data"
KINDS = ("dataset", "calibration", "measurement")


def _schema(name: str) -> dict:
    return json.loads((SCHEMAS / f"{name}.schema.json").read_text())


def validator(kind: str) -> jsonschema.Draft202012Validator:
    """A validator of ``kind`` whose relative $refs resolve beside it, as from the folder."""
    registry = Registry().with_resources(
        (p.resolve().as_uri(), Resource.from_contents(json.loads(p.read_text())))
        for p in SCHEMAS.glob("*.schema.json"))
    uri = (SCHEMAS / f"{kind}.schema.json").resolve().as_uri()
    return jsonschema.Draft202012Validator({"$ref": uri}, registry=registry)


def _errors(kind: str, document: dict) -> list[str]:
    return [f"{'/'.join(map(str, e.absolute_path))}: {e.message}"
            for e in validator(kind).iter_errors(document)]


@pytest.mark.parametrize("name", ["common", *KINDS])
def test_the_schemas_are_draft_2020_12(name):
    schema = _schema(name)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(schema)


def _stored(pattern: str) -> list[Path]:
    found = sorted(DATA.glob(pattern))
    assert found, pattern
    return found


@pytest.mark.parametrize("path", _stored("**/dataset.json"), ids=lambda p: p.parent.name)
def test_every_stored_dataset_follows_the_schema(path):
    assert _errors("dataset", json.loads(path.read_text())) == []


@pytest.mark.parametrize("path", _stored("**/reference/*.json"),
                         ids=lambda p: f"{p.parents[1].name}-{p.stem}")
def test_every_stored_calibration_follows_the_schema(path):
    assert _errors("calibration", json.loads(path.read_text())) == []


def _run(*args) -> None:
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exit_code == 0, result.output


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> dict[str, list[Path]]:
    """Files mmv writes, by kind: simulate (pan/tilt and arm eye-to-hand, board poses),
    calibrate (refine with cross-validation, park with leave-one-out, lm), measure, import."""
    tmp = tmp_path_factory.mktemp("written")
    out: dict[str, list[Path]] = {k: [] for k in KINDS}
    _run("simulate", tmp / "pt", "--groups", 3, "--poses-only", "--seed", 1)
    _run("simulate", tmp / "e2h", "--arm", "--eye-to-hand", "--groups", 3, "--poses-only",
         "--measure", 0, "--seed", 2)
    out["dataset"] += [tmp / "pt" / "dataset.json", tmp / "e2h" / "dataset.json"]
    _run("calibrate", tmp / "pt", "-o", tmp / "lm.json", "--method", "lm")
    _run("calibrate", tmp / "e2h", "-o", tmp / "e2h.json")
    _run("calibrate", DATA / "regression", "-o", tmp / "refine.json", "--cross-validate", 2)
    _run("calibrate", DATA / "regression", "-o", tmp / "loo.json", "--method", "park",
         "--leave-one-out")
    out["calibration"] += [tmp / n for n in ("lm.json", "e2h.json", "refine.json", "loo.json")]
    _run("measure", DATA / "regression", "--calibration", tmp / "refine.json",
         "-o", tmp / "measurement.json")
    out["measurement"].append(tmp / "measurement.json")
    # The arm session's own images and end poses, through mmv import as a JSON pose list
    # in row order (g00_s0.png .. g03_s2.png all end in a station's number).
    arm = load_dataset(DATA / "regression_arm")
    stations = [s for g in arm.groups for s in g]
    (tmp / "poses.json").write_text(json.dumps(
        [{"R": s.T_base_end[:3, :3].tolist(), "t": s.T_base_end[:3, 3].tolist()}
         for s in stations]))
    _run("import", tmp / "imported", "--images", f"{DATA}/regression_arm/images/g*.png",
         "--poses", tmp / "poses.json", "--pose-format", "json", "--units", "mm",
         "--board", "8x6", "--square", 25, "--intrinsics", DATA / "regression_arm")
    out["dataset"].append(tmp / "imported" / "dataset.json")
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_every_written_file_follows_the_schema(written, kind):
    assert written[kind]
    for path in written[kind]:
        assert _errors(kind, json.loads(path.read_text())) == [], path


def test_written_calibrations_carry_the_additions_and_the_optional_records(written):
    records = {p.stem: json.loads(p.read_text()) for p in written["calibration"]}
    for cal in records.values():
        assert set(cal["hand_eye"]) >= {"R", "t_mm", "q_xyzw", "t_m", "parent", "child"}
    assert records["e2h"]["hand_eye"]["parent"] == "base"
    # So that the schema has met them: refine's, cross-validation's and leave-one-out's.
    assert {"hand_eye_covariance", "cross_validation"} <= set(records["refine"])
    assert "leave_one_out" in records["loo"]


def _dataset() -> dict:
    return json.loads((DATA / "regression_arm" / "dataset.json").read_text())


def _calibration() -> dict:
    return json.loads((DATA / "regression_arm" / "reference" / "refine.json").read_text())


def _set(doc: dict, path: str, value) -> dict:
    """A copy of ``doc`` with ``path`` (keys and indices, '/'-separated) set; None deletes."""
    doc = copy.deepcopy(doc)
    *parents, last = [int(k) if k.isdigit() else k for k in path.split("/")]
    target = doc
    for key in parents:
        target = target[key]
    if value is None:
        del target[last]
    else:
        target[last] = value
    return doc


STATION = "groups/0/stations/1"
BROKEN_DATASETS = [
    ("format", "mmv-dataset/2"),
    ("board", None),
    ("board/inner_corners", [8]),
    ("board/square_mm", 0),
    ("board/type", "charuco"),
    ("camera/dist", [0.0] * 6),
    ("camera/image_size", [720, 0]),
    ("camera", None),
    ("setup", "eye_on_hand"),
    ("platform", None),
    (f"{STATION}/end_pose", None),
    (f"{STATION}/image", None),
    (f"{STATION}/end_pose/t_mm", [1.0, 2.0]),
    (f"{STATION}/image", "/etc/passwd"),
    ("groups/0/stations", []),
]


@pytest.mark.parametrize("path, value", BROKEN_DATASETS)
def test_the_schema_refuses_the_datasets_the_reader_refuses(tmp_path, path, value):
    doc = _set(_dataset(), path, value)
    assert _errors("dataset", doc), "the schema takes it"
    (tmp_path / "dataset.json").write_text(json.dumps(doc))
    with pytest.raises(InputError):
        load_dataset(tmp_path)


BROKEN_CALIBRATIONS = [
    ("method", "magic"),
    ("hand_eye/R", [[1.0, 0.0], [0.0, 1.0]]),
    ("hand_eye/parent", "base"),
    ("setup", "eye_on_hand"),
    ("camera/K", [[1.0]]),
    ("format", "mmv-measurement/1"),
]


@pytest.mark.parametrize("path, value", BROKEN_CALIBRATIONS)
def test_the_schema_refuses_the_calibrations_the_reader_refuses(tmp_path, path, value):
    doc = _set(_calibration(), path, value)
    assert _errors("calibration", doc), "the schema takes it"
    if path == "method":
        return  # the reader takes any method name; the schema knows mmv's
    (tmp_path / "c.json").write_text(json.dumps(doc))
    with pytest.raises(InputError):
        load_calibration(tmp_path / "c.json")


def test_a_failed_triple_has_neither_points_nor_metrics():
    triple = {"points_mm": None, "metrics": {"M_max_mm": 1.0, "M_mean_mm": 1.0,
                                             "D_max_mm": 1.0, "D_mean_mm": 1.0}}
    doc = {"format": "mmv-measurement/1", "frame": "base", "triples": [triple]}
    assert _errors("measurement", doc)
    triple["metrics"] = None
    assert _errors("measurement", doc) == []


def test_the_schemas_name_what_the_code_names():
    common = _schema("common")["$defs"]
    charuco = common["board"]["oneOf"][1]["properties"]
    assert tuple(charuco["dictionary"]["enum"]) == ARUCO_DICTIONARIES
    assert tuple(common["setup"]["enum"]) == SETUPS
    lengths = tuple(a["minItems"] for a in common["camera"]["properties"]["dist"]["anyOf"])
    assert lengths == DIST_LENGTHS
    assert sorted(_schema("calibration")["properties"]["method"]["enum"]) == sorted(METHODS)


def test_a_pose_is_a_rotation_and_a_translation_in_mm():
    pose = {"R": np.eye(3).tolist(), "t_mm": [1.0, 2.0, 3.0]}
    doc = _set(_dataset(), f"{STATION}/end_pose", pose)
    assert _errors("dataset", doc) == []
    assert _errors("dataset", _set(doc, f"{STATION}/end_pose/t_mm", None))


def test_a_chains_own_readings_follow_the_schema_only_under_its_kinematics():
    doc = json.loads((DATA / "regression" / "dataset.json").read_text())
    doc["platform"]["kinematics"] = {"joints": [
        {"name": "pan", "reading": "pan_deg", "axis": [0, 1, 0], "point_mm": [0, 0, 0]},
        {"name": "tilt", "reading": "tilt_deg", "axis": [1, 0, 0], "point_mm": [0, 0, 2],
         "tolerance": {"point_mm": 0.5, "scale": 0.001}}]}
    for group in doc["groups"]:
        for st in group["stations"]:
            st["pan_deg"], st["tilt_deg"] = st.pop("yaw_deg"), st.pop("pitch_deg")
    assert _errors("dataset", doc) == []
    bad = json.loads(json.dumps(doc))
    bad["platform"]["kinematics"]["joints"][1]["tolerance"]["wobble"] = 1
    assert _errors("dataset", bad)
    del doc["platform"]["kinematics"]
    assert _errors("dataset", doc)  # pan_deg is no reading of the ideal head
