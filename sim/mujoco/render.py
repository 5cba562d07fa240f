"""Off-screen rendering of RGB, metric depth and landmark segmentation.

One :class:`OffscreenRenderer` owns one OpenGL context, one ``MjrContext`` and
one ``MjvScene``. Depth and segmentation come from a single render pass (the
segmentation colours and the z-buffer of the same frame), which halves the
cost on a software rasterizer and makes the two agree pixel for pixel; the
model's ``offsamples`` is 0 so no multisampling blends edges.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import mujoco
import numpy as np

from sim.mujoco import BACKEND
from sim.mujoco.gl import (
    RenderBackendError,
    check_context_owner,
    check_fork_safety,
    current_check,
    gl_context_class,
    missing_backend_message,
    note_context_created,
)

MAX_GEOMS = 2000
"""Scene geom capacity (model geoms plus trajectory decorations)."""
N_GEOM_GROUPS = 6
"""MuJoCo's number of geom groups (``mjNGROUP``)."""
_OBJ_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)
"""``mjOBJ_GEOM`` as a plain int (the enum's attribute lookup costs more than the comparison)."""
_CAT_ALL = int(mujoco.mjtCatBit.mjCAT_ALL)
_RND_SEGMENT = int(mujoco.mjtRndFlag.mjRND_SEGMENT)
_RND_IDCOLOR = int(mujoco.mjtRndFlag.mjRND_IDCOLOR)
"""Enum members of every render call as plain ints (as :data:`_OBJ_GEOM`)."""


def groups_option(groups: Sequence[int]) -> mujoco.MjvOption:
    """A visualization option showing only the geom ``groups``."""
    opt = mujoco.MjvOption()
    for g in range(N_GEOM_GROUPS):
        opt.geomgroup[g] = 1 if g in groups else 0
    return opt


class OffscreenRenderer:
    """Renders a model's fixed cameras off-screen.

    The off-screen buffer is sized from the largest image requested; a later
    request for a larger image grows it (the model's ``offwidth``/``offheight``
    are raised and the render context rebuilt) instead of failing.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int, backend: str | None = BACKEND) -> None:
        """Create the contexts.

        Args:
            model: The compiled model (its ``vis.global_.offwidth`` may be raised).
            width: Largest image width expected, pixels.
            height: Largest image height expected, pixels.
            backend: ``"egl"`` or ``"osmesa"`` (default: the configured one).

        Raises:
            RenderBackendError: If no OpenGL context can be created.
            ForkedContextError: In a ``fork``-ed child of a process that has
                rendered (the context creation would hang; use ``"spawn"``); every
                render call raises it too in a child that inherited this renderer.

        """
        self.model = model
        self._backend = backend
        self._gl = None
        self._is_current = current_check(None)
        self._con = None
        self._owner: int | None = None
        self._scene = mujoco.MjvScene(model, maxgeom=MAX_GEOMS)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rgb = np.empty(0, dtype=np.uint8)
        self._rgb_bytes = np.zeros(1, dtype=np.uint8)
        self._depth = np.empty(0, dtype=np.float32)
        self._metric = np.empty(0)
        self._rects: dict[tuple[int, int], mujoco.MjrRect] = {}
        self._make_context(width, height)

    # -- contexts ---------------------------------------------------------------------
    def _make_context(self, width: int, height: int) -> None:
        glob = self.model.vis.global_
        glob.offwidth = max(int(glob.offwidth), int(width))
        glob.offheight = max(int(glob.offheight), int(height))
        self._free_contexts()
        check_fork_safety()
        cls = gl_context_class(self._backend)
        try:
            self._gl = cls(glob.offwidth, glob.offheight)
            self._is_current = current_check(self._gl)
            self._owner = os.getpid()
            note_context_created()
            self._gl.make_current()
            self._con = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
        except RenderBackendError:
            raise
        except Exception as exc:  # EGL/OSMesa raise various errors when the driver is missing
            self._free_contexts()
            raise RenderBackendError(missing_backend_message(f"{self._backend}: {exc}")) from None
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        # Reverse-Z depth keeps metric precision over the whole range.
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR

    def _free_contexts(self) -> None:
        if self._owner is not None and self._owner != os.getpid():
            # A context inherited through a fork is the parent's: touching it here would hang.
            self._con = self._gl = self._owner = None
            return
        if self._con is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def check_owner(self) -> None:
        """Raise, instead of hanging later, if this process did not create the renderer's context.

        Raises:
            ForkedContextError: In a ``fork``-ed child that inherited the renderer.

        """
        check_context_owner(self._owner)

    @property
    def buffer_size(self) -> tuple[int, int]:
        """Off-screen buffer (width, height), pixels."""
        return int(self._con.offWidth), int(self._con.offHeight)

    def ensure_size(self, width: int, height: int) -> None:
        """Grow the off-screen buffer if ``width`` × ``height`` does not fit."""
        if width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        bw, bh = self.buffer_size
        if width > bw or height > bh:
            self._make_context(max(width, bw), max(height, bh))

    def close(self) -> None:
        """Free the OpenGL resources (idempotent)."""
        self._free_contexts()

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown may have torn down OpenGL already
            pass

    # -- rendering ------------------------------------------------------------------------
    def _render(
        self,
        data: mujoco.MjData,
        camera_id: int,
        width: int,
        height: int,
        option: mujoco.MjvOption,
        segmentation: bool,
        decorate: object = None,
    ) -> mujoco.MjrRect:
        self.check_owner()
        if self._con is None:
            raise RuntimeError("renderer is closed")
        rect = self._rects.get((width, height))  # a size seen before fits the buffer (it never shrinks)
        if rect is None:
            self.ensure_size(width, height)
            rect = self._rect(width, height)
        if not self._is_current():
            self._gl.make_current()
        self._camera.fixedcamid = camera_id
        scene = self._scene
        mujoco.mjv_updateScene(self.model, data, option, None, self._camera, _CAT_ALL, scene)
        if decorate is not None:
            decorate(scene)
        flags = scene.flags
        flags[_RND_SEGMENT] = flags[_RND_IDCOLOR] = segmentation
        mujoco.mjr_render(rect, self._scene, self._con)
        return rect

    def _rect(self, width: int, height: int) -> mujoco.MjrRect:
        rect = self._rects.get((width, height))
        if rect is None:
            rect = self._rects[(width, height)] = mujoco.MjrRect(0, 0, width, height)
        return rect

    def _buffers(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """The read-back buffers of a size, allocated once: RGB (H, W, 3) uint8 and the z-buffer (H, W) float32.

        The RGB buffer has one spare byte at its end, so :meth:`_segment_ids` can
        read each pixel's three bytes as one unaligned 32-bit word.
        """
        if self._rgb.shape != (height, width, 3):
            self._rgb_bytes = np.zeros(height * width * 3 + 1, dtype=np.uint8)
            self._rgb = self._rgb_bytes[:-1].reshape(height, width, 3)
            self._depth = np.empty((height, width), dtype=np.float32)
        return self._rgb, self._depth

    def _segment_ids(self, height: int, width: int) -> np.ndarray:
        """Segmentation colour R | G << 8 | B << 16 of every pixel of the RGB buffer, (H, W) uint32.

        One little-endian word per pixel, starting at its R byte and masked to
        three bytes: the same integers as combining the channels one by one.
        """
        words = np.ndarray((height, width), dtype="<u4", buffer=self._rgb_bytes, strides=(3 * width, 3))
        return words & np.uint32(0xFFFFFF)

    def rgb(
        self,
        data: mujoco.MjData,
        camera_id: int,
        width: int,
        height: int,
        option: mujoco.MjvOption,
        decorate: object = None,
    ) -> np.ndarray:
        """An RGB image (H, W, 3) uint8, row 0 at the top.

        ``decorate(scene)`` may append geoms (e.g. a trajectory) before rendering.
        """
        rect = self._render(data, camera_id, width, height, option, False, decorate)
        rgb, _ = self._buffers(width, height)
        mujoco.mjr_readPixels(rgb, None, rect, self._con)
        return np.flipud(rgb).copy()

    def depth_and_segmentation(
        self,
        data: mujoco.MjData,
        camera_id: int,
        width: int,
        height: int,
        option: mujoco.MjvOption,
        geom_labels: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Metric depth and segmentation labels from one render pass.

        Args:
            data: Simulation state.
            camera_id: Fixed camera id.
            width: Image width, pixels.
            height: Image height, pixels.
            option: Which geom groups to show.
            geom_labels: Label of every model geom, (ngeom,) ints (−1 for none).

        Returns:
            ``(depth, labels)``: depth (H, W) float32 in metres along the optical
            axis, and the label of the geom seen at each pixel (H, W) int32, −1 for
            background or unlabelled geoms.

        """
        labels, zbuffer = self.segmentation_and_zbuffer(data, camera_id, width, height, option, geom_labels)
        return self.linear_depth(zbuffer), labels

    def segmentation_and_zbuffer(
        self,
        data: mujoco.MjData,
        camera_id: int,
        width: int,
        height: int,
        option: mujoco.MjvOption,
        geom_labels: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`depth_and_segmentation` with the depth left as the z-buffer: ``(labels, z-buffer)``.

        The z-buffer (H, W) float32, row 0 at the top, is a view of the renderer's
        own buffer, valid until the next render; :meth:`linear_depth` of it (or of
        a copy) is the metric depth. A caller that may not need the depth (a frame
        with nothing to measure) thus pays for it only where it does.
        """
        rect = self._render(data, camera_id, width, height, option, True)
        rgb, depth = self._buffers(width, height)
        mujoco.mjr_readPixels(rgb, depth, rect, self._con)
        scene = self._scene
        # Segmentation colour k + 1 encodes scene geom k; 0 is the background.
        count, geoms = scene.ngeom, scene.geoms
        lut = np.full(count + 1, -1, dtype=np.int32)
        for k in range(count):
            geom = geoms[k]
            if geom.objtype == _OBJ_GEOM and geom.segid >= 0:
                lut[geom.segid + 1] = geom_labels[geom.objid]
        # Row 0 of the GL buffer is the image's bottom: index in flipped order, so the labels come out top first;
        # "clip" maps a colour beyond the last geom to it, as min(id, ngeom) does.
        labels = np.take(lut, self._segment_ids(height, width)[::-1], mode="clip")
        return labels, np.flipud(depth)

    def depth(
        self, data: mujoco.MjData, camera_id: int, width: int, height: int, option: mujoco.MjvOption
    ) -> np.ndarray:
        """Metric depth alone (H, W) float32, metres (reads only the z-buffer)."""
        rect = self._render(data, camera_id, width, height, option, True)
        _, depth = self._buffers(width, height)
        mujoco.mjr_readPixels(None, depth, rect, self._con)
        return self.linear_depth(np.flipud(depth))

    def bare_render_seconds(
        self,
        data: mujoco.MjData,
        camera_id: int,
        width: int,
        height: int,
        option: mujoco.MjvOption,
        frames: int,
        segmentation: bool = True,
    ) -> float:
        """Seconds per frame of a bare ``mjr_render`` + ``mjr_readPixels`` loop of the scene in ``data``.

        The depth and segmentation pass (``segmentation=False``: the RGB pass)
        with nothing around it: the scene is updated once and the buffers are
        kept, so this is the limit a step's render can reach.

        Raises:
            ValueError: For a non-positive ``frames``.

        """
        if isinstance(frames, bool) or not isinstance(frames, int) or frames <= 0:
            raise ValueError(f"frames must be a positive integer, got {frames!r}")
        rect = self._render(data, camera_id, width, height, option, segmentation)
        rgb, depth = self._buffers(width, height)
        depth_out = depth if segmentation else None
        mujoco.mjr_readPixels(rgb, depth_out, rect, self._con)
        start = time.perf_counter()
        for _ in range(frames):
            mujoco.mjr_render(rect, self._scene, self._con)
            mujoco.mjr_readPixels(rgb, depth_out, rect, self._con)
        return (time.perf_counter() - start) / frames

    def linear_depth(self, zbuffer: np.ndarray) -> np.ndarray:
        """Reverse-Z buffer values -> metric depth, metres (float32).

        With reverse Z the buffer holds b = n (f − z) / ((f − n) z) for eye depth
        z, near n and far f, so z = f n / ((f − n) b + n), evaluated in float64
        in a buffer kept across calls.
        """
        extent = float(self.model.stat.extent)
        near = float(self.model.vis.map.znear) * extent
        far = float(self.model.vis.map.zfar) * extent
        zbuffer = np.asarray(zbuffer)
        if self._metric.shape != zbuffer.shape:
            self._metric = np.empty(zbuffer.shape)
        b = self._metric
        b[...] = zbuffer  # the buffer's float32 values, exact in float64
        b *= far - near
        b += near
        np.divide(far * near, b, out=b)
        return b.astype(np.float32)


def camera_id(model: mujoco.MjModel, name: str) -> int:
    """Id of the camera ``name``.

    Raises:
        ValueError: If the model has no such camera.

    """
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cid < 0:
        raise ValueError(f"model has no camera named {name!r}")
    return cid
