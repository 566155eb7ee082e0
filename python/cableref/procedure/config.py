"""``[procedure]`` of a cell: thresholds, saturations, timing and safety of the referencing."""

from __future__ import annotations

from dataclasses import dataclass

from cableref.base.domain import SettleMode, StrategyName
from cableref.procedure.correction import CorrectionParams

#: The thresholds' and saturations' defaults are the core's (written once, in the Rust core).
_CORRECTION = CorrectionParams()


@dataclass(frozen=True)
class ProcedureConfig:
    """``[procedure]``: thresholds, saturations, timing and safety of the referencing procedure."""

    threshold_angle_deg: float = _CORRECTION.threshold_angle_deg
    threshold_position_mm: float = _CORRECTION.threshold_position_mm
    saturation_angle_deg: float = _CORRECTION.saturation_angle_deg
    saturation_position_mm: float = _CORRECTION.saturation_position_mm
    settle_s: float = 2.0
    window_s: float = 2.5
    min_frames: int = 5
    max_reprojection_px: float = 1.0
    max_iterations: int = 40
    timeout_s: float = 900.0
    divergence_iterations: int = 3
    stall_iterations: int = 10
    min_move_s: float = 0.2
    strategy: StrategyName = "paper"
    frame_timeout_s: float = 5.0
    #: "fixed": wait settle_s after a move (the paper); "timestamps": skip the frames the camera
    #: captured before the move ended plus vibration_settle_s, and start measuring at once.
    #: "still": count only the frames arriving the camera's latency (``[camera] latency_ms``;
    #: ``settle_s`` when the cell has none) after the move ended, and start measuring once the
    #: pose measured from them has held still within the sensor's noise for ``still_frames``
    #: frames in a row; status ``not_still`` when it has not within ``still_timeout_s``.
    settle_mode: SettleMode = "fixed"
    vibration_settle_s: float = 0.3
    still_frames: int = 4
    still_timeout_s: float = 10.0
    #: End a window once every standard error is below this fraction of its threshold (0: off).
    early_stop_fraction: float = 0.0
    #: Strategy jacobian: a rough guess of the lever arm from P to P' in H_P (m), a tape-measure
    #: figure; the sensitivity it starts from is corrected after every move anyway.
    lever_guess_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The envelope: how far from the run's start pose the procedure may ever command the
    #: platform, in position (mm) and in orientation (deg, the geodesic angle); a correction past
    #: either is refused before sending and the run ends with status ``envelope``.
    max_total_correction_mm: float = 50.0
    max_total_correction_deg: float = 5.0

    @property
    def correction(self) -> CorrectionParams:
        return CorrectionParams(
            threshold_angle_deg=self.threshold_angle_deg,
            threshold_position_mm=self.threshold_position_mm,
            saturation_angle_deg=self.saturation_angle_deg,
            saturation_position_mm=self.saturation_position_mm,
        )
