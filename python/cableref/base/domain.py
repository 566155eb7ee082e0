"""The domain's closed sets, as types that mypy checks and tuples that validators list.

Each set is written once here; cell files, the command line, the procedure and the reports use
these names.
"""

from __future__ import annotations

from typing import Literal, get_args

#: Which sensor part sits on the platform (P'): the pattern (camera fixed to the ground, G = the
#: camera: homing) or the camera (G = the pattern: task-space referencing). See docs/DESIGN.md.
Mounting = Literal["camera_fixed", "camera_on_platform"]
MOUNTINGS: tuple[Mounting, ...] = get_args(Mounting)

#: Correction strategies: the paper's (eqs. 10 to 15), geodesic, jacobian.
StrategyName = Literal["paper", "geodesic", "jacobian"]
STRATEGIES: tuple[StrategyName, ...] = get_args(StrategyName)

#: How a measurement waits after a move: "fixed" waits ``settle_s`` (the paper); "timestamps"
#: skips the frames captured before the move ended plus ``vibration_settle_s`` (it needs the
#: camera's capture stamps); "still" needs no stamps: it counts only the frames that arrive the
#: camera's latency after the move ended, and starts once the measured pose has held still
#: within the sensor's noise for ``still_frames`` frames in a row.
SettleMode = Literal["fixed", "timestamps", "still"]
SETTLE_MODES: tuple[SettleMode, ...] = get_args(SettleMode)

#: The simulated cell's ground truth (``[sim] plant``): "rigid" (inextensible cables, a constant
#: strain and length offsets: least squares of the true robot), "elastic" (straight elastic
#: cables in static equilibrium with the platform's weight), "catenary" (Irvine's elastic
#: catenary: elastic cables sagging under their own weight).
PlantKind = Literal["rigid", "elastic", "catenary"]
PLANT_KINDS: tuple[PlantKind, ...] = get_args(PlantKind)

#: Where the commands go: the simulated cell in process, or a TwinCAT PLC over ADS.
ControllerKind = Literal["sim", "ads"]
CONTROLLER_KINDS: tuple[ControllerKind, ...] = get_args(ControllerKind)

#: What the ADS bridge sends: target poses (MOVE_POSE: the PLC interpolates, as a CNC does) or
#: the 1 ms cable set-points of the trajectory (MOVE_CABLES).
AdsMode = Literal["pose", "cables"]
ADS_MODES: tuple[AdsMode, ...] = get_args(AdsMode)

#: How a controller's ``halt()`` went: the controller confirmed the stop ("acknowledged": on ADS,
#: the PLC latched the HALT), the stop could not be confirmed in time ("timed_out": on ADS, the
#: link was gone; the PLC then stops on its heartbeat watchdog), or nothing was moving
#: ("not_needed").
HaltResult = Literal["acknowledged", "timed_out", "not_needed"]
HALT_RESULTS: tuple[HaltResult, ...] = get_args(HaltResult)

#: The kinds of pattern the pose sensor measures: a printed chessboard (its detector a setting of
#: the pattern: ``chessboard-sb`` is the sector-based one), ChArUco board or grid of AprilTags
#: (``apriltag-grid``), or ``scene``, a planar textured surface in view (its own features, no
#: printed pattern).
PatternKind = Literal["chessboard", "charuco", "apriltag-grid", "scene"]
PATTERN_KINDS: tuple[PatternKind, ...] = get_args(PatternKind)

#: The local features the scene sensor matches (OpenCV's ORB, AKAZE or SIFT).
SceneFeatures = Literal["orb", "akaze", "sift"]
SCENE_FEATURES: tuple[SceneFeatures, ...] = get_args(SceneFeatures)
