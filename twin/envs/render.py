"""RGB images of the rig through MuJoCo's offscreen renderer (``mujoco.Renderer``).

The image is drawn from a display copy of the MJCF in its scene (``models/scene.xml``: a
floor, a sky and lights) with the pitch and yaw hinges set from a state sample, so it works
the same for the twin and for a MAVLink rig. Offscreen rendering needs an OpenGL context. On
a machine without a display and with ``MUJOCO_GL`` unset, importing :mod:`twin.envs` chooses
``MUJOCO_GL=egl`` (GPU or Mesa's EGL) before MuJoCo is imported, and the first render says
so; ``MUJOCO_GL=osmesa`` (software) is the other choice. Without a context,
:class:`RenderUnavailable` says how to get one.
"""

from __future__ import annotations

import os
import warnings

import mujoco
import numpy as np

from twin import display
from twin.plant.model_builder import ModelIndex, build_model
from twin.plant.params import HeliParams

__all__ = ["RigRenderer", "RenderUnavailable", "CAMERA"]

#: Free camera of the image: looking at the pivot from the front-left, slightly above.
CAMERA = {"distance": 1.1, "azimuth": 135.0, "elevation": -20.0, "lookat": (0.0, 0.0, 0.25)}


class RenderUnavailable(RuntimeError):
    """No OpenGL context for offscreen rendering (the message says how to get one)."""


def _gl_errors() -> tuple[type[BaseException], ...]:
    """What creating a MuJoCo renderer raises without a usable OpenGL context, by backend:
    ``mujoco.FatalError`` (glfw without a display), PyOpenGL's ``OpenGL.error.Error``
    (osmesa without its library), ``RuntimeError`` (a bad ``MUJOCO_GL``), ``ImportError``
    and ``OSError`` (a GL library that does not load)."""
    errors: list[type[BaseException]] = [mujoco.FatalError, RuntimeError, ImportError, OSError]
    try:
        from OpenGL.error import Error as GLError
    except ImportError:
        pass
    else:
        errors.append(GLError)
    return tuple(errors)


class RigRenderer:
    """Offscreen images of a rig of ``params``.

    Parameters
    ----------
    params
        Plant parameters (the geometry follows the MJCF built from them).
    width, height
        Image size, pixels.

    Raises
    ------
    RenderUnavailable
        MuJoCo could not create an OpenGL context.
    """

    def __init__(self, params: HeliParams, *, width: int = 480, height: int = 480) -> None:
        self.params = params
        self.model = build_model(params, backlash=False, scene=True)
        self.data = mujoco.MjData(self.model)
        self.idx = ModelIndex.of(self.model)
        chosen = display.CHOSEN_GL is not None and os.environ.get("MUJOCO_GL") == display.CHOSEN_GL
        try:
            self._renderer = mujoco.Renderer(self.model, height=height, width=width)
        except _gl_errors() as exc:
            backend = os.environ.get("MUJOCO_GL", "(unset: glfw, needs a display)")
            how = ("chosen by twin.envs: " + display.NO_DISPLAY) if chosen else "set"
            raise RenderUnavailable(
                f"render_mode='rgb_array' needs an OpenGL context and MuJoCo could not create "
                f"one with MUJOCO_GL={backend} ({how}): {exc}. On a machine without a "
                f"display, set MUJOCO_GL=egl or MUJOCO_GL=osmesa before importing mujoco "
                f"(or import twin.envs first).") from None
        if chosen:
            warnings.warn(f"rendering with MUJOCO_GL={display.CHOSEN_GL}: {display.NO_DISPLAY} "
                          "and MUJOCO_GL was unset (set MUJOCO_GL to choose another backend)",
                          RuntimeWarning, stacklevel=3)
        cam = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(self.model, cam)
        cam.distance = CAMERA["distance"]
        cam.azimuth = CAMERA["azimuth"]
        cam.elevation = CAMERA["elevation"]
        cam.lookat[:] = CAMERA["lookat"]
        self.camera = cam

    def render(self, state: np.ndarray) -> np.ndarray:
        """The image (height, width, 3) uint8 of the rig at [theta, psi, ...] (rad)."""
        s = np.asarray(state, dtype=float)
        self.data.qpos[list(self.idx.qpos)] = s[0:2]
        mujoco.mj_forward(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self.camera)
        return self._renderer.render()

    def close(self) -> None:
        """Release the OpenGL context."""
        self._renderer.close()
