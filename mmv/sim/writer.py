"""A synthetic session written as a dataset folder: images, ``truth.json``, ``dataset.json``.

Same config, same bytes. A failure half-way (a full disk) leaves no half session."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.formats.files import json_bytes, refuse_existing, write_bytes_atomic, write_files_atomic
from mmv.sim.synthetic import SyntheticSession, depth_map_path, synthesize
from mmv.sim.world import SimConfig


def refuse_simulated(out_dir: Path, replace: bool = False) -> None:
    """Check, before any rendering, that ``out_dir`` may take a new session: an InputError
    when it holds a dataset or a truth file (unless ``replace``, the CLI's ``--force``), or
    when its files cannot be written (:func:`mmv.formats.files.check_output`)."""
    refuse_existing(out_dir, ("dataset.json", "truth.json"), "a simulated session",
                    "add --force to replace it, or choose another folder", replace)


def simulate_session(config: SimConfig, out_dir: Path, progress=None) -> dict:
    """Run the capture protocol on the simulator and write ``dataset.json`` and ``truth.json``.

    The session is :func:`mmv.sim.synthetic.synthesize`'s; this only writes it, each image as
    soon as it is made (:func:`write_session` writes one made already).

    Parameters
    ----------
    config : the session.
    out_dir : folder to write into (created). Images go to ``images/``.
    progress : optional callable(done, total) for long renders.

    Returns
    -------
    The truth record written to ``truth.json``. Its layout: ``hand_eye`` (X), ``T_base_board``,
    ``camera``, ``corners_base_mm`` (every corner id, in order), ``groups`` and ``measure``
    (one record per station: pan/tilt the true angles; arm the true ``T_base_end``,
    ``T_cam_board`` and the view's tilt, azimuth and roll; with occlusion also ``occluders``
    and ``hidden_ids``), ``intrinsics_board_poses`` and ``config``. Arm sessions add
    ``"setup": "eye_in_hand"``.
    """
    out_dir = Path(out_dir)
    with _session_files(out_dir, not config.poses_only, config.intrinsics_images > 0) as write:
        # Each image is written as soon as it is made, while the next one renders.
        session = synthesize(config, progress=progress, on_image=write)
        _write_depths(session, out_dir, write)
        return _write_manifests(session, out_dir)


def write_session(session: SyntheticSession, out_dir: Path) -> dict:
    """Write a synthetic session's dataset folder (as :func:`simulate_session` does): its
    images, then ``truth.json`` and ``dataset.json``. Returns the truth record."""
    out_dir = Path(out_dir)
    with _session_files(out_dir, session.views == "images",
                        bool(session.dataset_json.get("intrinsics_images"))) as write:
        for name, image in session.images.items():
            write(name, image)
        _write_depths(session, out_dir, write)
        return _write_manifests(session, out_dir)


@contextlib.contextmanager
def _session_files(out_dir: Path, images: bool, intrinsics: bool
                   ) -> Iterator[Callable[[str, NDArray[np.uint8]], None]]:
    """The session's folders made, and a writer of its images; everything this made is
    removed again when the block fails (a full disk half-way leaves no half session)."""
    made: list[Path] = []

    def write(name: str, image: NDArray) -> None:
        path = out_dir / name
        existed = path.exists()
        if not path.parent.exists():
            path.parent.mkdir()
            made.append(path.parent)
        if image.dtype == np.uint8:
            _write_png(path, image)
        else:
            buffer = io.BytesIO()
            np.save(buffer, image)
            write_bytes_atomic(path, buffer.getvalue())
        if not existed:
            made.append(path)

    try:
        made += _make_folders(out_dir, images, intrinsics)
        yield write
    except BaseException:
        for path in reversed(made):
            with contextlib.suppress(OSError):
                path.rmdir() if path.is_dir() else path.unlink()
        raise


def _make_folders(out_dir: Path, images: bool, intrinsics: bool) -> list[Path]:
    """The session's folders; the ones this call created, outermost first."""
    made = [p for p in reversed([out_dir, *out_dir.parents]) if not p.exists()]
    out_dir.mkdir(parents=True, exist_ok=True)
    for wanted, sub in ((images, "images"), (intrinsics, "intrinsics")):
        if wanted and not (out_dir / sub).exists():
            (out_dir / sub).mkdir()
            made.append(out_dir / sub)
    return made


def _write_depths(session: SyntheticSession, out_dir: Path,
                  write: Callable[[str, NDArray], None]) -> None:
    """A scene session's depth maps, where truth.json names them (float32 .npy, mm)."""
    for image, depth in session.depths.items():
        write(depth_map_path(image), depth)


def _write_manifests(session: SyntheticSession, out_dir: Path) -> dict:
    """``truth.json``, then ``dataset.json``: a folder with a manifest has all its images."""
    # Both or neither (truth first): a session half there would mislead the next run.
    write_files_atomic([(out_dir / "truth.json", json_bytes(session.truth_json)),
                        (out_dir / "dataset.json", json_bytes(session.dataset_json))])
    return session.truth_json


def _write_png(path: Path, image: NDArray[np.uint8]) -> None:

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {path}")
    write_bytes_atomic(path, buf.tobytes())
