"""``mmv import`` never loses a user's file (issue 24, item 2): it makes the dataset whole
beside its place, checks it, then moves it in; refuses a folder that holds what it would
write; and leaves nothing behind when it fails, or when another import gets there first.

The races are made deterministic by running the second import at the seam where the first
one stands (its lock, its commit), not by timing two processes.
"""

from __future__ import annotations

import errno
import fcntl
import os
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

import mmv.formats.files as files
from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.cli import main
from mmv.errors import InputError, OutputError
from mmv.formats import importer
from mmv.formats.dataset import load_dataset
from mmv.formats.importer import PoseRow, import_dataset

SIZE = (64, 48)
CAMERA = CameraModel(SIZE, np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]]),
                     np.zeros(5))
BOARD = Board((8, 6), 25.0)
N = 4


def _pose(i: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [100.0 * i, 0.0, 500.0]
    return T


def _images(folder: Path, ext: str = ".png") -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(4)
    paths = []
    for i in range(1, N + 1):
        path = folder / f"image-{i}{ext}"
        assert cv2.imwrite(str(path), rng.integers(0, 255, SIZE[::-1], dtype=np.uint8))
        paths.append(path)
    return paths


def _pairs(images: list[Path]) -> list[tuple[Path, PoseRow]]:
    return [(p, PoseRow(f"poses.csv: row {i}", p.name, _pose(i)))
            for i, p in enumerate(images, 1)]


def _import(out: Path, images: list[Path]):
    return import_dataset(out, _pairs(images), BOARD, CAMERA)


def _tree(root: Path) -> dict[str, bytes | str]:
    """Every file, link and folder under ``root``, with a file's content."""
    out: dict[str, bytes | str] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = ("-> " + str(p.readlink()) if p.is_symlink() else
                    "folder" if p.is_dir() else p.read_bytes())
    return out


def _left_behind(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.startswith(".") and ".tmp" in p.name]


def _check_whole(out: Path, sources: list[Path]) -> None:
    dataset = load_dataset(out)
    (stations,) = dataset.groups
    assert [s.image.name for s in stations] == [p.name for p in sources]
    for s, src in zip(stations, sources):
        assert not os.path.islink(out / "images" / src.name)
        assert s.image.read_bytes() == src.read_bytes()
    assert not _left_behind(out)


# --- what OUT_DIR already holds ------------------------------------------------------------

def test_a_file_the_import_would_write_is_refused_and_kept(tmp_path):
    images = _images(tmp_path / "src")
    out = tmp_path / "ds"
    (out / "images").mkdir(parents=True)
    (out / "images" / "image-1.png").write_bytes(b"the user's own image")
    before = _tree(tmp_path)
    with pytest.raises(InputError, match=r"ds/images/image-1\.png exists; mmv import never "
                                         r"replaces a file it did not make"):
        _import(out, images)
    assert _tree(tmp_path) == before


def test_a_link_where_an_image_goes_is_refused(tmp_path):
    images = _images(tmp_path / "src")
    out = tmp_path / "ds"
    (out / "images").mkdir(parents=True)
    (out / "images" / "image-2.png").symlink_to(images[1])
    before = _tree(tmp_path)
    with pytest.raises(InputError, match=r"images/image-2\.png exists"):
        _import(out, images)
    assert _tree(tmp_path) == before


def test_a_file_where_the_images_folder_goes_is_refused(tmp_path):
    images = _images(tmp_path / "src")
    out = tmp_path / "ds"
    out.mkdir()
    (out / "images").write_text("not a folder")
    with pytest.raises(InputError, match=r"ds/images exists and is not a folder"):
        _import(out, images)
    assert (out / "images").read_text() == "not a folder"
    assert sorted(os.listdir(out)) == ["images"]


def test_an_existing_empty_folder_is_fine_and_other_files_are_kept(tmp_path):
    images = _images(tmp_path / "src")
    empty = tmp_path / "empty"
    empty.mkdir()
    _import(empty, images)
    _check_whole(empty, images)
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "README").write_text("the rig, 3 May")
    _import(notes, images)
    _check_whole(notes, images)
    assert (notes / "README").read_text() == "the rig, 3 May"


def test_images_already_in_the_images_folder_stay_as_they_are(tmp_path):
    # A user who put the images where the dataset keeps them imports them in place.
    out = tmp_path / "ds"
    images = _images(out / "images")
    inodes = [p.stat().st_ino for p in images]
    _import(out, images)
    _check_whole(out, images)
    assert [p.stat().st_ino for p in images] == inodes
    assert sorted(os.listdir(out)) == ["dataset.json", "images"]


def test_a_dataset_is_not_overwritten(tmp_path):
    images = _images(tmp_path / "src")
    out = tmp_path / "ds"
    _import(out, images)
    before = _tree(tmp_path)
    with pytest.raises(InputError, match=r"already holds a dataset \(dataset\.json\)"):
        _import(out, images)
    assert _tree(tmp_path) == before


# --- symbolic links, and images that are not whole ------------------------------------------

def test_a_linked_source_image_is_imported_as_the_file_it_points_to(tmp_path):
    real = _images(tmp_path / "real")
    links = tmp_path / "links"
    links.mkdir()
    for p in real:
        (links / p.name).symlink_to(p)
    sources = sorted(links.iterdir())
    result = _import(tmp_path / "ds", sources)
    _check_whole(tmp_path / "ds", real)
    assert len(result.dataset.groups[0]) == N


def test_a_relative_link_is_resolved_from_its_own_folder(tmp_path, monkeypatch):
    real = _images(tmp_path / "real")
    links = tmp_path / "links"
    links.mkdir()
    for p in real:
        (links / p.name).symlink_to(Path("..") / "real" / p.name)
    monkeypatch.chdir(tmp_path)
    _import(Path("ds"), [Path("links") / p.name for p in real])
    _check_whole(tmp_path / "ds", real)


@pytest.mark.parametrize("ext, keep, message", [
    (".png", 0.5, r"image-3\.png: not a whole PNG file: cut short in its IDAT chunk"),
    # Only the last chunk gone: libpng alone would take it without a word.
    (".png", -12, r"image-3\.png: not a whole PNG file: cut short after \d+ bytes, before "
                  r"its IEND chunk"),
    (".jpg", 0.9, r"image-3\.jpg: not a readable image \(its pixels do not decode\)"),
])
def test_an_image_cut_short_is_refused_by_name(tmp_path, ext, keep, message):
    images = _images(tmp_path / "src", ext)
    data = images[2].read_bytes()
    images[2].write_bytes(data[:keep] if keep < 0 else data[:int(len(data) * keep)])
    with pytest.raises(InputError, match=message):
        _import(tmp_path / "ds", images)
    assert not (tmp_path / "ds").exists()


def test_a_corrupt_png_chunk_is_refused_by_name(tmp_path):
    images = _images(tmp_path / "src")
    data = bytearray(images[1].read_bytes())
    data[60] ^= 0xFF  # inside IDAT
    images[1].write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"image-2\.png: not a whole PNG file: its IDAT "
                                         r"chunk at byte \d+ is corrupt"):
        _import(tmp_path / "ds", images)
    assert not (tmp_path / "ds").exists()


def test_a_cut_short_image_through_the_cli_is_one_line(tmp_path):
    images = _images(tmp_path / "src")
    images[0].write_bytes(images[0].read_bytes()[:100])
    (tmp_path / "poses.csv").write_text(
        "".join(f"image-{i}.png,0.{i},0,0.5,0,0,0,1\n" for i in range(1, N + 1)))
    import_dataset(tmp_path / "intr", _pairs(_images(tmp_path / "other")), BOARD, CAMERA)
    r = CliRunner().invoke(main, [
        "import", str(tmp_path / "ds"), "--images", str(tmp_path / "src" / "*.png"),
        "--poses", str(tmp_path / "poses.csv"), "--pose-format", "csv-quat",
        "--board", "8x6", "--square", "25", "--intrinsics", str(tmp_path / "intr")])
    assert r.exit_code == 2, r.output
    assert r.stderr.count("\n") == 1 and "image-1.png: not a whole PNG file" in r.stderr
    assert not (tmp_path / "ds").exists()


# --- a full disk --------------------------------------------------------------------------

def _disk_full_on(call: int):
    real = files._write_fully
    calls = []

    def write(fd: int, data: bytes) -> None:
        calls.append(1)
        if len(calls) == call:
            os.write(fd, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data)

    return write


def test_a_full_disk_at_dataset_json_leaves_the_folder_as_it_was(tmp_path, monkeypatch):
    images = _images(tmp_path / "src")
    out = tmp_path / "ds"
    out.mkdir()
    (out / "README").write_text("kept")
    monkeypatch.setattr(files, "_write_fully", _disk_full_on(1))
    with pytest.raises(OutputError, match=r"ds/dataset\.json: cannot write: No space left"):
        _import(out, images)
    assert _tree(out) == {"README": b"kept"}


@pytest.mark.parametrize("full_at", [1, 3, N + 1])
def test_a_full_disk_while_copying_leaves_nothing(tmp_path, monkeypatch, full_at):
    # Images on another file system are copied, each through the one writer.
    images = _images(tmp_path / "src")

    def no_link(src, dst, **kwargs):
        raise OSError(errno.EXDEV, "Invalid cross-device link")

    monkeypatch.setattr(importer.os, "link", no_link)
    monkeypatch.setattr(files, "_write_fully", _disk_full_on(full_at))
    with pytest.raises(OutputError, match=r"ds/(images/image-\d\.png|dataset\.json): cannot "
                                          r"write: No space left"):
        _import(tmp_path / "new" / "ds", images)
    assert not (tmp_path / "new").exists(), "the folders made for the import are gone"


def test_copies_when_nothing_links(tmp_path, monkeypatch):
    images = _images(tmp_path / "src")

    def no_link(src, dst, **kwargs):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(importer.os, "link", no_link)
    _import(tmp_path / "ds", images)
    _check_whole(tmp_path / "ds", images)


def test_a_failure_while_moving_into_place_takes_back_what_was_moved(tmp_path, monkeypatch):
    images = _images(tmp_path / "src")
    out = tmp_path / "ds"
    out.mkdir()
    real = os.link
    calls = []

    def fails_at_the_third_move(src, dst, **kwargs):
        if ".mmv-import-" in str(src):
            calls.append(dst)
            if len(calls) == 3:
                raise OSError(errno.EIO, "Input/output error")
        return real(src, dst, **kwargs)

    monkeypatch.setattr(importer.os, "link", fails_at_the_third_move)
    with pytest.raises(OutputError, match=r"ds/images/image-3\.png: cannot write: Input/output"):
        _import(out, images)
    assert _tree(out) == {}


# --- two imports into one folder ------------------------------------------------------------

def test_a_second_import_while_the_first_moves_in_is_refused(tmp_path, monkeypatch):
    first, second = _images(tmp_path / "a"), _images(tmp_path / "b")
    out = tmp_path / "ds"
    refused = []
    real = importer._NewDataset.commit

    def commit_with_a_rival(self, entries):
        # The first import holds the folder: the second runs to its end meanwhile.
        with pytest.raises(InputError) as e:
            _import(out, second)
        refused.append(str(e.value))
        real(self, entries)

    monkeypatch.setattr(importer._NewDataset, "commit", commit_with_a_rival)
    _import(out, first)
    assert refused == [f"{out}: another mmv import is writing into it; wait for it to end, "
                       "or import into another folder"]
    _check_whole(out, first)


def test_a_rival_that_claims_the_new_folder_first_wins_whole(tmp_path, monkeypatch):
    # The first import makes the folder; before it locks it, a second one locks it and runs
    # to its end. The first then finds a dataset and refuses; the second's is whole.
    first, second = _images(tmp_path / "a"), _images(tmp_path / "b")
    out = tmp_path / "ds"
    real = fcntl.flock
    calls = []

    def flock_after_a_rival(fd, operation):
        calls.append(fd)
        if len(calls) == 1:  # the first import's lock: the rival's own goes through
            _import(out, second)
        return real(fd, operation)

    monkeypatch.setattr(fcntl, "flock", flock_after_a_rival)
    with pytest.raises(InputError, match=r"ds already holds a dataset \(dataset\.json\)"):
        _import(out, first)
    _check_whole(out, second)


def test_a_lock_held_elsewhere_refuses_at_once(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(InputError, match="another mmv import is writing into it"):
            _import(out, _images(tmp_path / "src"))
    finally:
        os.close(fd)
    assert os.listdir(out) == []


def test_two_imports_at_once_give_one_dataset_and_one_refusal(tmp_path):
    # Whichever order the threads take, one import is whole and the other refused: the
    # outcome, not the timing, is what is checked.
    sources = {"a": _images(tmp_path / "a"), "b": _images(tmp_path / "b")}
    out = tmp_path / "ds"
    start = threading.Barrier(2)
    outcome: dict[str, object] = {}

    def run(name: str) -> None:
        start.wait()
        try:
            outcome[name] = _import(out, sources[name])
        except InputError as e:
            outcome[name] = e

    threads = [threading.Thread(target=run, args=(name,)) for name in sources]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    won = [name for name, o in outcome.items() if not isinstance(o, InputError)]
    assert len(won) == 1, outcome
    (lost,) = set(sources) - set(won)
    assert isinstance(outcome[lost], InputError)
    _check_whole(out, sources[won[0]])
