"""``mmv measure --stations``: any stations of a dataset, without editing it."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.calibration.geometry import homogeneous, matrix_from_rotvec
from mmv.calibration.triangulation import axes_meeting_point, widest_view_sets
from mmv.cli import main
from mmv.errors import GeometryError, InputError
from mmv.formats.dataset import load_dataset
from mmv.measure import AUTO_TRIPLES, with_stations

DATA = Path(__file__).parents[2] / "data"


def _looking_at(p, centres):
    """Camera poses at ``centres`` whose optical axes (z) pass through ``p``."""
    out = []
    for c in centres:
        z = (p - c) / np.linalg.norm(p - c)
        x = np.cross([0.0, 0.0, 1.0], z)
        x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0, 0])
        out.append(homogeneous(np.column_stack([x, np.cross(z, x), z]), c))
    return out


def test_the_axes_meet_where_the_views_look():
    p = np.array([10.0, -20.0, 500.0])
    poses = _looking_at(p, [np.array([x, y, 0.0]) for x, y in [(0, 0), (200, 0), (0, 150),
                                                              (-100, -80)]])
    np.testing.assert_allclose(axes_meeting_point(poses), p, atol=1e-9)
    with pytest.raises(GeometryError, match="parallel"):
        axes_meeting_point([homogeneous(np.eye(3), [x, 0.0, 0.0]) for x in (0, 10, 20)])


def test_the_widest_sets_are_disjoint_and_best_first():
    p = np.zeros(3)
    # Centres on a circle 500 mm from p: the widest triple spreads round it.
    angles = np.radians([0, 5, 10, 120, 125, 240, 245])
    poses = _looking_at(p, [500 * np.array([np.cos(a), np.sin(a), 0.3]) for a in angles])
    sets = widest_view_sets(poses, 3, 3)
    assert sets[0] in {(0, 3, 5), (0, 3, 6), (0, 4, 5), (0, 4, 6), (1, 3, 5), (1, 3, 6),
                       (1, 4, 5), (1, 4, 6), (2, 3, 5), (2, 3, 6), (2, 4, 5), (2, 4, 6)}
    assert len(sets) == 2 and not set(sets[0]) & set(sets[1])
    rotated = [homogeneous(matrix_from_rotvec([0, 0, 0.3]), [0, 0, 0]) @ T for T in poses]
    assert widest_view_sets(rotated, 3, 3) == sets


def test_stations_by_index_and_by_group():
    dataset = load_dataset(DATA / "regression_arm")
    chosen = with_stations(dataset, ["0,4,8", "1:0,2:1"], np.eye(4))
    assert [[s.where for s in t] for t in chosen.measure] == [
        ["groups[0].stations[0]", "groups[1].stations[1]", "groups[2].stations[2]"],
        ["groups[1].stations[0]", "groups[2].stations[1]"]]
    for bad, match in [(["0,99"], "'99' is no station"), (["3"], "two or more"),
                       (["2,2"], "two or more"), (["auto", "0,1"], "give it alone")]:
        with pytest.raises(InputError, match=match):
            with_stations(dataset, bad, np.eye(4))


def test_an_arm_set_is_measured_by_its_widest_triples_in_place_of_its_own(tmp_path):
    cal = tmp_path / "cal.json"
    runner = CliRunner()
    assert runner.invoke(main, ["calibrate", str(DATA / "regression_arm"), "--method", "park",
                                "-o", str(cal)]).exit_code == 0
    out = tmp_path / "m.json"
    result = runner.invoke(main, ["measure", str(DATA / "regression_arm"), "--calibration",
                                  str(cal), "-o", str(out), "--stations", "auto"])
    assert result.exit_code == 0, result.output
    # The calibration groups' stations, not the dataset's measure triple (measure[0]).
    assert result.output.startswith("triple 0: groups[")
    m = json.loads(out.read_text())
    assert 1 <= len(m["triples"]) <= AUTO_TRIPLES
    # The board's squares, measured from the calibrated motion: within a millimetre.
    assert all(t["metrics"]["D_mean_mm"] < 1.0 for t in m["triples"])


def test_many_views_are_grown_into_sets_not_tried_all():
    from mmv.calibration.triangulation import EXHAUSTIVE_VIEWS

    rng = np.random.default_rng(2)
    p = np.zeros(3)
    n = 4 * EXHAUSTIVE_VIEWS
    angles = rng.uniform(0, 2 * np.pi, n)
    poses = _looking_at(p, [500 * np.array([np.cos(a), np.sin(a), 0.3]) for a in angles])
    sets = widest_view_sets(poses, 3, 3)
    assert len(sets) == 3 and len({i for s in sets for i in s}) == 9
    # Round a circle, the best triple's worst pair is near 120 deg apart in azimuth.
    spread = np.sort(np.degrees(angles[list(sets[0])]) % 360)
    gaps = np.diff(np.concatenate([spread, [spread[0] + 360]]))
    assert gaps.min() > 90
