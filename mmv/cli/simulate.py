"""``mmv simulate``: a simulated capture session written as a dataset folder."""

from __future__ import annotations

from pathlib import Path

import click

from mmv.cli.common import MmvCommand, charuco_squares_option, session_option
from mmv.cli.output import Output, quiet_option, renamed_option
from mmv.errors import InputError
from mmv.formats.limits import MAX_SIM_GROUPS, MAX_SIM_INTRINSICS_IMAGES, MAX_SIM_OCCLUDERS

# Options that only one kind of session uses: naming one for the other kind is a mistake.
_PAN_TILT_ONLY = ("alpha_deg", "beta_deg", "encoder_resolution_deg", "motion_error_deg",
                  "board_roll_deg", "axis_offset_mm", "axis_skew_deg", "encoder_scale_ppm",
                  "backlash_deg", "both_directions", "scene", "scene_distance_mm",
                  "scene_texture")
# mmv.sim.scenes' SCENES and TEXTURES, named here so that the CLI loads no numpy to parse
# (tests/mmv/cli/test_cli_simulate.py holds them equal).
SCENE_NAMES = ("wall", "planes", "box")
TEXTURE_NAMES = ("blobs", "fine", "dots")
_ARM_ONLY = ("arm_tilt_deg", "arm_roll_range_deg", "arm_translation_noise_mm",
             "arm_rotation_noise_deg", "arm_correlated_noise", "eye_to_hand")
_CHARUCO_ONLY = ("marker_mm", "dictionary")


@click.command(cls=MmvCommand)
@click.argument("out_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--groups", default=7, show_default=True,
              type=click.IntRange(0, MAX_SIM_GROUPS), help="Calibration groups.")
@session_option("alpha_deg")
@session_option("beta_deg")
@session_option("distance_mm",
                help="Board distance from the camera at the home pose (arm: of every view), mm.")
@session_option("board")
@click.option("--board-type", type=click.Choice(["chessboard", "charuco"]),
              default="chessboard", show_default=True, help="The board's kind.")
@click.option("--charuco", "squares", default=None, metavar="SXxSY",
              callback=charuco_squares_option,
              help="ChArUco board of SXxSY squares (not inner corners; docs/formats.md 'squares'), "
                   "OpenCV's layout; implies --board-type charuco.  [default: 5x7]")
@session_option("square_mm")
@renamed_option("--marker-mm", "--marker", "marker_mm",
                type=float, default=None,
                help="ChArUco marker side, mm.  [default: 0.7 x --square-mm]")
@click.option("--dictionary", default=None,
              help="ChArUco ArUco dictionary (OpenCV's name).  [default: DICT_5X5_100]")
@renamed_option("--board-roll-deg", "--board-roll", "board_roll_deg",
                default=0.0, show_default=True,
                help="Pan/tilt: the board mounted rolled about its normal by this, deg.")
@click.option("--occlusion", default=0.0, show_default=True,
              help="Fraction of stations (0..1) whose board is partly hidden by occluders.")
@click.option("--occluders", default=1, show_default=True,
              type=click.IntRange(1, MAX_SIM_OCCLUDERS),
              help="With --occlusion: occluders in each hidden station.")
@click.option("--arm", is_flag=True,
              help="A 6-DOF arm session: eye-in-hand camera on a flange, the board on the "
                   "table, end_pose stations with the robot's pose noise.")
@click.option("--eye-to-hand", is_flag=True,
              help="With --arm: the camera fixed above the table and the board on the flange "
                   "(X = T_base_cam).")
@renamed_option("--arm-tilt-deg", "--arm-tilt", "arm_tilt_deg",
                default=30.0, show_default=True,
                help="With --arm: largest tilt of the view from the board's normal, deg.")
@renamed_option("--arm-roll-range-deg", "--arm-roll-range", "arm_roll_range_deg",
                default=360.0, show_default=True,
                help="With --arm: camera roll about its axis, uniform over this range, deg.")
@renamed_option("--arm-translation-noise-mm", "--arm-translation-noise", "arm_translation_noise_mm",
                default=0.1, show_default=True,
                help="With --arm: robot pose noise, std per axis, mm.")
@renamed_option("--arm-rotation-noise-deg", "--arm-rotation-noise", "arm_rotation_noise_deg",
                default=0.02, show_default=True,
                help="With --arm: robot pose noise, std per axis, deg.")
@click.option("--arm-correlated-noise", "arm_correlated_noise", default=0.0,
              show_default=True,
              help="With --arm: share (0..1) of the robot's pose noise that is a smooth "
                   "function of the pose, as a miscalibrated arm's is.")
@renamed_option("--encoder-resolution-deg", "--encoder-resolution", "encoder_resolution_deg",
                default=0.036, show_default=True,
                help="Encoder resolution, deg per count (0: exact).")
@click.option("--axis-offset-mm", "axis_offset_mm", default=0.0, show_default=True,
              help="An imperfect head: the pitch axis misses the yaw axis by this, mm.")
@click.option("--axis-skew-deg", "axis_skew_deg", default=0.0, show_default=True,
              help="An imperfect head: the pitch axis off square to the yaw axis, deg.")
@click.option("--encoder-scale-ppm", "encoder_scale_ppm", default=0.0, show_default=True,
              help="An imperfect head: each encoder's count off its nominal angle, ppm.")
@click.option("--backlash-deg", "backlash_deg", default=0.0, show_default=True,
              help="An imperfect head: each joint's backlash, deg (stations record their "
                   "approach).")
@click.option("--both-directions", "both_directions", is_flag=True,
              help="Every other triple steps the other way (-alpha, -beta), so each joint "
                   "is reached from both sides: for backlash and --kinematics.")
@click.option("--scene", "scene", default=None, type=click.Choice(SCENE_NAMES),
              help="The measure triples view a textured scene of known geometry (truth.json "
                   "holds it and a depth map per view): wall, planes (three at several "
                   "depths and a wall) or box (in front of the board).")
@click.option("--scene-distance-mm", "scene_distance_mm", default=None, type=float,
              help="With --scene: its depth, mm (the wall's, the farthest plane's; the "
                   "board's for box) [default: --distance-mm].")
@click.option("--scene-texture", "scene_texture", default="blobs", show_default=True,
              type=click.Choice(TEXTURE_NAMES), help="With --scene: its surfaces' texture.")
@session_option("motion_error_deg")
@session_option("image_noise")
@renamed_option("--blur-px", "--blur", "blur_px",
                default=0.7, show_default=True, help="Optical blur, px.")
@click.option("--poses-only", is_flag=True,
              help="Write board poses (PnP on noisy corners) instead of images.")
@renamed_option("--corner-noise-px", "--corner-noise", "corner_noise_px",
                default=0.1, show_default=True, help="With --poses-only: corner noise std, px.")
@click.option("--measure", "measure_triples", default=1, show_default=True,
              type=click.IntRange(0, MAX_SIM_GROUPS), help="Measure triples for mmv measure.")
@click.option("--intrinsics-images", default=0, show_default=True,
              type=click.IntRange(0, MAX_SIM_INTRINSICS_IMAGES),
              help="Also render this many views for intrinsics calibration.")
@click.option("--no-camera", is_flag=True,
              help="Leave the intrinsics out of dataset.json (needs --intrinsics-images).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Random seed: same seed, same bytes.")
@click.option("--force", is_flag=True, help="Replace a dataset already in OUT_DIR.")
@quiet_option
@click.pass_context
def simulate(ctx: click.Context, out_dir: Path, board: tuple[int, int], no_camera: bool,
             force: bool, quiet: bool, **options) -> None:
    """Simulate a bionic-eye (or, with --arm, a robot arm's) capture session into OUT_DIR
    (dataset.json and truth.json)."""
    from mmv.sim.writer import refuse_simulated, simulate_session

    config = _simulate_config(ctx, board, no_camera, options)
    refuse_simulated(out_dir, force)
    out = Output(quiet)
    with out.progress("rendering") as progress:
        simulate_session(config, out_dir, progress=None if config.poses_only else progress)
    out.say(f"wrote {out_dir / 'dataset.json'} and {out_dir / 'truth.json'}")


def _simulate_config(ctx: click.Context, board: tuple[int, int], no_camera: bool,
                     options: dict):
    """The SimConfig of ``mmv simulate``'s options; an option the session would ignore is an
    :class:`InputError` naming it."""
    from click.core import ParameterSource

    from mmv.sim.world import SimConfig

    flags = {p.name: p.opts[0] for p in ctx.command.params}
    given = {n for n in flags if ctx.get_parameter_source(n) is not ParameterSource.DEFAULT}

    def refuse(names, why: str) -> None:
        named = [flags[n] for n in names if n in given]
        if named:
            raise InputError(f"{', '.join(named)}: {why}")

    if options["squares"] is not None and "board_type" in given and \
            options["board_type"] == "chessboard":
        raise InputError("--charuco: gives a ChArUco board's squares; drop --board-type "
                         "chessboard")
    if options["squares"] is not None:
        options["board_type"] = "charuco"
    if options["board_type"] == "charuco":
        refuse(["board"], "a chessboard's inner corners; a ChArUco board's size is "
                          "--charuco SXxSY (squares)")
    else:
        refuse(_CHARUCO_ONLY, "ChArUco options; add --board-type charuco or --charuco SXxSY")
    if options["arm"]:
        refuse(_PAN_TILT_ONLY, "pan/tilt options; an --arm session draws its own views "
                               "(--arm-tilt-deg, --arm-roll-range-deg) and robot noise")
    else:
        refuse(_ARM_ONLY, "options of --arm sessions")
    if not options["occlusion"]:
        refuse(["occluders"], "needs --occlusion (the fraction of stations to hide)")
    if options["scene"] is None:
        refuse(["scene_distance_mm", "scene_texture"], "need --scene")
    return SimConfig(inner_corners=board, write_camera=not no_camera, **options)
