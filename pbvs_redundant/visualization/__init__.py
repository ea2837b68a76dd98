"""Views of a run: a meshcat 3D scene and animation, and image-plane figures.

``SceneViewer`` draws the arm, its camera and frustum, the target with its feature points,
the estimate as a ghost, the reference g_d, walls and the camera path; ``export_html``
writes a run as a self-contained ``animation.html``; ``serve_result`` serves it on
127.0.0.1. meshcat is imported only when a viewer is made; matplotlib only when a figure
is drawn.
"""

from .html_export import export_html
from .image_plane import plot_feature_trajectories, plot_image_plane
from .scene import DEFAULT_ROBOT_COLOR, SceneViewer, external_references, serve_result
from .server import MeshcatServer, ViewerDependencyError, ViewerError

__all__ = [
    "DEFAULT_ROBOT_COLOR",
    "MeshcatServer",
    "SceneViewer",
    "ViewerDependencyError",
    "ViewerError",
    "export_html",
    "external_references",
    "plot_feature_trajectories",
    "plot_image_plane",
    "serve_result",
]
