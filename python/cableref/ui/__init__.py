"""The operator's live view: a local web page during referencing (or without a run, ``cableref
view``) with the annotated camera image, the target's ghost, the convergence plot, the iteration
table and a HALT button. Starlette served by uvicorn in a thread beside the loop; see
:mod:`cableref.ui.live` (the state) and :mod:`cableref.ui.server` (the page and its security)."""

from cableref.ui.live import LiveView
from cableref.ui.overlay import ghost_points, target_pose_in_camera
from cableref.ui.server import DEFAULT_HOST, LiveServer, LiveViewError, create_app

__all__ = [
    "DEFAULT_HOST",
    "LiveServer",
    "LiveView",
    "LiveViewError",
    "create_app",
    "ghost_points",
    "target_pose_in_camera",
]
