"""``mmv import`` and ``mmv export``: datasets from other tools' files, calibrations for them
(docs/formats.md, "mmv import" and "mmv export").

:mod:`mmv.cli.main` registers :data:`import_` and :data:`export`. The work is in
:mod:`mmv.formats.importer` and :mod:`mmv.formats.exporter`; these commands parse, call and
write.
"""

from __future__ import annotations

from pathlib import Path

import click

from mmv.cli.common import MmvCommand, charuco_squares_option, inner_corners_option
from mmv.cli.output import Output, echo_result, quiet_option, renamed_option
from mmv.formats.limits import ANGULAR_PRECISION_DEG, SQUARE_MM, TRANSLATION_PRECISION_MM
from mmv.formats.setups import SETUPS

# The choices are spelled out here rather than imported, so that ``mmv --help`` loads no
# format module; tests/mmv/formats/test_import.py and test_export.py check that they agree.
POSE_FORMATS = ("visp", "csv-matrix", "csv-quat", "json")
POSE_LAYOUTS = ("row-major", "column-major")
EXPORT_FORMATS = ("opencv", "ros", "tf", "launch", "urdf", "matrix")
ROS_LAYOUTS = ("easy_handeye", "easy_handeye2")
UNITS = ("m", "mm")


@click.command("export", cls=MmvCommand)
@click.argument("calibration", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--format", "fmt", required=True, type=click.Choice(EXPORT_FORMATS),
              help="opencv: FileStorage YAML with the intrinsics; ros: easy_handeye (0.4 and "
                   "later) YAML; tf: a static_transform_publisher command; launch: a ROS 2 "
                   "launch file publishing it; urdf: a <robot> with the fixed joint and its "
                   "links; matrix: the 4x4.")
@click.option("-o", "--output", default=None, metavar="FILE",
              help="Write here instead of stdout ('-' is stdout).")
@click.option("--units", default="m", show_default=True, type=click.Choice(UNITS),
              help="Unit of the translation, for matrix and opencv; the others are in "
                   "metres and refuse mm.")
@click.option("--layout", default=None, type=click.Choice(ROS_LAYOUTS),
              help="With --format ros: easy_handeye (ROS 1) or easy_handeye2 (ROS 2).  "
                   "[default: easy_handeye]")
@click.option("--ros1", "tf_form", flag_value="ros1", default=None,
              help="With --format tf: ROS 1's rosrun line, positional arguments.")
@click.option("--positional", "tf_form", flag_value="positional",
              help="With --format tf: ros2 run with the positional arguments every ROS 2 "
                   "release takes (the default's named flags are newer).")
@click.option("--camera-link", default=None, metavar="NAME",
              help="With --format urdf: X ends in NAME_optical_frame, and the REP 103 joint "
                   "NAME -> NAME_optical_frame gives the camera link (x forward) its pose.")
@click.option("--parent-frame", default=None,
              help="Name of X's parent frame.  [default: end; base eye-to-hand]")
@click.option("--child-frame", default=None,
              help="Name of X's child frame.  [default: camera; camera_optical_frame in ros, "
                   "tf, launch and urdf]")
@quiet_option
def export(calibration: Path, fmt: str, output: str | None, units: str, layout: str | None,
           tf_form: str | None, camera_link: str | None, parent_frame: str | None,
           child_frame: str | None, quiet: bool) -> None:
    """Write CALIBRATION (calibration.json) for another tool: X = T_parent_child.

    The camera frame X ends in is the optical frame (z forward, x right, y down). Frame
    names are letters, digits, '_' and '/'.
    """
    from mmv.formats.calibration_file import load_calibration
    from mmv.formats.exporter import export_calibration
    from mmv.formats.files import check_output, write_bytes_atomic

    if output not in (None, "-"):
        check_output(output, "-o", [calibration])
    text = export_calibration(load_calibration(calibration), fmt, units, parent_frame,
                              child_frame, layout=layout, tf_form=tf_form,
                              camera_link=camera_link)
    if output in (None, "-"):
        echo_result(text, nl=False)
        return
    write_bytes_atomic(Path(output), text.encode("utf-8"))
    Output(quiet).note(f"wrote {output}")


@click.command("import", cls=MmvCommand)
@click.argument("out_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--images", "images_glob", default=None, metavar="GLOB",
              help="The station images (quote the glob: 'data/image-*.png').")
@click.option("--poses", "poses_glob", default=None, metavar="FILE_OR_GLOB",
              help="The end poses T_base_end: one file per image (visp), or one file.")
@click.option("--measure-images", "measure_glob", default=None, metavar="GLOB",
              help="Also a measure group: these images (with --measure-poses, in the same "
                   "pose format), for mmv measure.")
@click.option("--measure-poses", "measure_poses_glob", default=None, metavar="FILE_OR_GLOB",
              help="The end poses of --measure-images, paired with them as --poses are.")
@click.option("--pose-format", default=None, type=click.Choice(POSE_FORMATS),
              help="The poses' format (with --images and --poses).")
@click.option("--pose-layout", default="row-major", show_default=True,
              type=click.Choice(POSE_LAYOUTS),
              help="How csv-matrix rows (and json R) lay out the matrix.")
@click.option("--units", default="m", show_default=True, type=click.Choice(UNITS),
              help="Unit of the poses' translations.")
@click.option("--bag", type=click.Path(path_type=Path), default=None,
              help="Images and tf from a ROS bag instead of --images and --poses: a ROS 1 "
                   ".bag, or a ROS 2 bag (its folder, .db3 or .mcap).")
@click.option("--image-topic", default=None, metavar="TOPIC",
              help="With --bag: the sensor_msgs/Image or CompressedImage topic.")
@click.option("--base-frame", default=None, metavar="FRAME",
              help="With --bag: the robot base's tf frame.")
@click.option("--end-frame", default=None, metavar="FRAME",
              help="With --bag: the end's (flange's) tf frame; T_base_end is looked up in tf.")
@click.option("--max-pose-gap-ms", type=float, default=50.0, show_default=True,
              help="With --bag: drop an image whose stamp lies further than this from the tf "
                   "samples its pose is interpolated between.")
@click.option("--board", default=None, metavar="COLSxROWS", callback=inner_corners_option,
              help="A chessboard of COLSxROWS inner corners.")
@click.option("--charuco", "squares", default=None, metavar="SXxSY",
              callback=charuco_squares_option,
              help="A ChArUco board of SXxSY squares (OpenCV's layout).")
@renamed_option("--square-mm", "--square", "square_mm", required=True,
                type=click.FloatRange(SQUARE_MM.low, SQUARE_MM.high), help="Square side, mm.")
@renamed_option("--marker-mm", "--marker", "marker_mm", default=None,
                type=click.FloatRange(SQUARE_MM.low, SQUARE_MM.high),
                help="With --charuco: marker side, mm.")
@click.option("--dictionary", default=None,
              help="With --charuco: OpenCV's ArUco dictionary, e.g. DICT_5X5_100.")
@click.option("--intrinsics", type=click.Path(path_type=Path), default=None,
              help="OpenCV FileStorage YAML/XML, ROS camera_info or CameraInfo YAML, ViSP "
                   "camera XML, Kalibr camchain (cam0), or an mmv calibration or dataset; "
                   "told by content.")
@click.option("--intrinsics-camera", default=None, metavar="NAME",
              help="With --intrinsics: the camera to read from a file of several (ViSP's "
                   "<name>, Kalibr's cam1).  [default: a ViSP file's only camera, Kalibr's "
                   "cam0]")
@click.option("--intrinsics-images", "intrinsics_glob", default=None, metavar="GLOB",
              help="Board images to calibrate the intrinsics from instead; the distortion "
                   "model is what the views determine.")
@click.option("--setup", default="eye_in_hand", show_default=True, type=click.Choice(SETUPS),
              help="eye_in_hand: the camera on the end; eye_to_hand: the board on the end.")
@click.option("--rotation-precision-deg", default=0.05, show_default=True,
              type=click.FloatRange(ANGULAR_PRECISION_DEG.low, ANGULAR_PRECISION_DEG.high),
              help="The robot's angular precision, deg: the screening interval.")
@click.option("--translation-precision-mm", default=None,
              type=click.FloatRange(TRANSLATION_PRECISION_MM.low, TRANSLATION_PRECISION_MM.high),
              help="The robot's position precision, mm: refine's prior.  [default: 0.1]")
@quiet_option
def import_(out_dir: Path, images_glob: str | None, poses_glob: str | None,
            measure_glob: str | None, measure_poses_glob: str | None,
            pose_format: str | None, pose_layout: str, units: str, bag: Path | None,
            image_topic: str | None, base_frame: str | None, end_frame: str | None,
            max_pose_gap_ms: float,
            board: tuple[int, int] | None, squares: tuple[int, int] | None, square_mm: float,
            marker_mm: float | None, dictionary: str | None, intrinsics: Path | None,
            intrinsics_camera: str | None, intrinsics_glob: str | None, setup: str,
            rotation_precision_deg: float, translation_precision_mm: float | None,
            quiet: bool) -> None:
    """Make OUT_DIR/dataset.json of images and robot poses other tools wrote, or of a ROS
    bag's images and tf (--bag)."""
    from mmv.formats.importer import expand_glob, import_dataset, pair_stations, read_poses

    the_board = _board(board, squares, square_mm, marker_mm, dictionary)
    if (intrinsics is None) == (intrinsics_glob is None):
        raise click.UsageError("give --intrinsics FILE or --intrinsics-images GLOB (one)")
    if intrinsics_camera is not None and intrinsics is None:
        raise click.UsageError("--intrinsics-camera names a camera of --intrinsics FILE")
    # The intrinsics first: a bag, or a glob of images, takes longer to read than they to
    # refuse.
    camera, source = _read_camera(intrinsics, intrinsics_camera)
    bag_options = {"--image-topic": image_topic, "--base-frame": base_frame,
                   "--end-frame": end_frame}
    file_options = {"--images": images_glob, "--poses": poses_glob,
                    "--pose-format": pose_format}
    if (measure_glob is None) != (measure_poses_glob is None):
        raise click.UsageError("give --measure-images and --measure-poses together")
    if bag is not None:
        if measure_glob is not None:
            raise click.UsageError("--measure-images: for image and pose files, not --bag")
        given = [option for option, value in file_options.items() if value is not None]
        if given:
            raise click.UsageError(f"--bag replaces --images, --poses and --pose-format "
                                   f"(given {', '.join(given)})")
        missing = [option for option, value in bag_options.items() if value is None]
        if missing:
            raise click.UsageError(f"--bag needs --image-topic, --base-frame and --end-frame "
                                   f"(missing {', '.join(missing)})")
        if units != "m":
            raise click.UsageError("--units: a bag's tf is in metres (REP 103)")
        if pose_layout != "row-major":
            raise click.UsageError("--pose-layout is for csv-matrix and json pose files")
        _import_bag(out_dir, bag, image_topic, base_frame, end_frame, max_pose_gap_ms,
                    the_board, camera, source, intrinsics_glob, setup, rotation_precision_deg,
                    translation_precision_mm, quiet)
        return
    missing = [option for option, value in file_options.items() if value is None]
    if missing:
        raise click.UsageError(f"give --images, --poses and --pose-format, or --bag (missing "
                               f"{', '.join(missing)})")
    given = [option for option, value in bag_options.items() if value is not None]
    if click.get_current_context().get_parameter_source("max_pose_gap_ms") == \
            click.core.ParameterSource.COMMANDLINE:
        given.append("--max-pose-gap-ms")
    if given:
        raise click.UsageError(f"{', '.join(given)}: for --bag only")
    assert images_glob is not None and poses_glob is not None and pose_format is not None
    images = expand_glob(images_glob, "--images")
    poses, notes = read_poses(expand_glob(poses_glob, "--poses"), pose_format, units,
                              pose_layout)
    pairs, paired_by = pair_stations(images, poses)
    measure_pairs: list = []
    if measure_glob is not None:
        assert measure_poses_glob is not None
        measure_poses, measure_notes = read_poses(
            expand_glob(measure_poses_glob, "--measure-poses"), pose_format, units, pose_layout)
        measure_pairs, _ = pair_stations(expand_glob(measure_glob, "--measure-images"),
                                         measure_poses)
        notes = (*notes, *measure_notes)
    calibration_images = [] if intrinsics_glob is None else \
        expand_glob(intrinsics_glob, "--intrinsics-images")
    result = import_dataset(out_dir, pairs, the_board, camera, calibration_images, setup,
                            rotation_precision_deg, translation_precision_mm, notes, paired_by,
                            measure_pairs)
    Output(quiet).say(_summary(result, source))


def _import_bag(out_dir: Path, bag: Path, image_topic, base_frame, end_frame,
                max_pose_gap_ms: float, board, camera, source: str,
                intrinsics_glob: str | None, setup: str, rotation_precision_deg: float,
                translation_precision_mm: float | None, quiet: bool) -> None:
    from mmv.formats.bag_import import import_bag
    from mmv.formats.importer import expand_glob

    calibration_images = [] if intrinsics_glob is None else \
        expand_glob(intrinsics_glob, "--intrinsics-images")
    result = import_bag(out_dir, bag, image_topic, base_frame, end_frame, board, camera,
                        calibration_images, setup, rotation_precision_deg,
                        translation_precision_mm, max_pose_gap_ms)
    Output(quiet).say(_summary(result, source))


def _board(inner: tuple[int, int] | None, squares: tuple[int, int] | None, square_mm: float,
           marker_mm: float | None, dictionary: str | None):
    from mmv.calibration.boards import Board

    if (inner is None) == (squares is None):
        raise click.UsageError("give --board COLSxROWS (a chessboard) or --charuco SXxSY (one)")
    if inner is not None:
        if marker_mm is not None or dictionary is not None:
            raise click.UsageError("--marker-mm and --dictionary are for --charuco boards")
        return Board(inner, square_mm)
    if marker_mm is None or dictionary is None:
        raise click.UsageError("--charuco needs --marker-mm MM and --dictionary NAME")
    return Board.charuco(squares, square_mm, marker_mm, dictionary)


def _read_camera(intrinsics: Path | None, name: str | None = None):
    """The camera of ``--intrinsics`` (``name``: which, of a file of several) and where it
    came from, in words (the file, its kind, what reading chose); (None, "") without one."""
    from mmv.formats.camera_files import read_intrinsics_file

    if intrinsics is None:
        return None, ""
    read = read_intrinsics_file(intrinsics, name)
    chose = "".join(f"; {n}" for n in read.notes)
    return read.camera, f"from {intrinsics} ({read.kind}{chose})"


def _summary(result, source: str) -> str:
    dataset = result.dataset
    (stations,) = dataset.groups
    names = [s.image.name for s in stations]
    if result.intrinsics is not None:
        camera = (f"calibrated from {len(dataset.intrinsics_images)} images, "
                  f"{result.intrinsics.rms_px:.3f} px RMS")
    else:
        camera = source
    w, h = dataset.camera.image_size
    lines = [f"{len(stations)} stations ({names[0]} .. {names[-1]}), paired by "
             f"{result.paired_by}; {dataset.setup}; {dataset.board.describe()}",
             f"camera {w}x{h}, {camera}",
             *([f"measure group: {len(dataset.measure[0])} stations"] if dataset.measure
               else []),
             *(f"Note: {n}" for n in result.notes),
             f"wrote {dataset.root / 'dataset.json'}"]
    return "\n".join(lines)
