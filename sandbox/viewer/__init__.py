"""Viewer backends for :class:`sandbox.runner.Runner`: a window, a video file, or nothing.

The GGUI modules are imported lazily, so ``import sandbox`` never needs a
Vulkan driver or a display.
"""

__all__ = ["ViewerWindow", "ViewerVideo", "ViewerNull", "OrbitCamera", "DrawOptions", "SceneRenderer",
           "OutputError"]


def __getattr__(name):
    if name == "ViewerWindow":
        from .window import ViewerWindow
        return ViewerWindow
    if name in ("ViewerVideo", "ViewerNull", "OutputError"):
        from . import video
        return getattr(video, name)
    if name == "OrbitCamera":
        from .camera import OrbitCamera
        return OrbitCamera
    if name in ("DrawOptions", "SceneRenderer"):
        from . import render
        return getattr(render, name)
    raise AttributeError(name)
