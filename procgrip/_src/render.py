"""Contact sheets of grippers: one row per gripper, columns open (s=0) / half (s=0.5) / closed (s=1).

Each tile is drawn from a fixed free camera at the gripper's -Y side (so +X, the closing axis, runs
left to right and +Z, the approach axis, points up), slightly above and to the side, framed by the
gripper's bounding box over the three postures. The swept-volume boxes are drawn into the scene:
the open box (orange) in the open tile, the half box (blue) in the half tile, as a translucent box
with opaque edges.

Two backends:
- `mujoco`: MuJoCo's offscreen renderer (`mujoco.Renderer`), headless through EGL by default;
- `matplotlib`: a fallback for machines without OpenGL: the convex hull of each collision geom
  drawn as 3-D polygons with the same camera angles.
`backend="auto"` takes `mujoco` when a GL context can be created, else `matplotlib`.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Iterable, Sequence

import mujoco
import numpy as np

from procgrip._src import geometry
from procgrip._src.errors import GripperError
from procgrip._src.gripper import Gripper
from procgrip._src.real import real_gripper, real_gripper_names
from procgrip._src.registry import generate

POSTURES = (("open", 0.0), ("half", 0.5), ("closed", 1.0))
# Camera of every tile: MuJoCo free-camera angles in degrees. Azimuth 90 looks along +Y (from the
# -Y side, +X to the right); the offset and the elevation give a little depth.
AZIMUTH = 70.0
ELEVATION = -20.0
FRAME_MARGIN = 1.08  # the bbox fills 1/1.08 of the tile
BOX_STYLE = {  # posture -> (face rgba, edge rgba)
    "open": ((1.0, 0.55, 0.0, 0.22), (1.0, 0.45, 0.0, 1.0)),
    "half": ((0.1, 0.45, 1.0, 0.22), (0.05, 0.35, 1.0, 1.0)),
}
BACKGROUND = (0.93, 0.93, 0.95)
EDGES = ((0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7))


# ---- GL backend ------------------------------------------------------------------------------
def ensure_gl_backend(default: str = "egl") -> str:
    """Select a headless GL backend for `mujoco.Renderer` unless `MUJOCO_GL` says otherwise.

    MuJoCo picks its GL context class when `mujoco` is imported (GLFW on Linux by default, which
    needs a display). `procgrip` imports `mujoco`, so setting `MUJOCO_GL` in a CLI comes too late;
    when it was unset at import time, this sets it and swaps the context class MuJoCo's renderer
    uses for the headless one. Returns the backend name in effect.
    """
    wanted = os.environ.get("MUJOCO_GL", "").lower().strip() or default
    os.environ["MUJOCO_GL"] = wanted
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # older layout: the context is chosen in mujoco.gl_context
        from mujoco import gl_context  # type: ignore[no-redef]
    if getattr(gl_context, "_MUJOCO_GL", None) == "" and wanted in ("egl", "osmesa"):
        # mujoco was imported with MUJOCO_GL unset and took GLFW: switch to the headless context
        try:
            if wanted == "egl":
                from mujoco.egl import GLContext
            else:
                from mujoco.osmesa import GLContext
        except Exception:  # noqa: BLE001 - keep MuJoCo's choice; the Renderer fails and we fall back
            return "glfw"
        gl_context.GLContext = GLContext
        gl_context._MUJOCO_GL = wanted
    return wanted


# ---- geometry of a tile ----------------------------------------------------------------------
def _camera_axes(azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up) unit vectors of a MuJoCo free camera with these angles (degrees)."""
    az, el = np.deg2rad(azimuth), np.deg2rad(elevation)
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return forward, right, np.cross(right, forward)


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners (8, 3) of an axis-aligned box; corner 4 ix + 2 iy + iz takes hi where its bit is 1."""
    grid = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
    return np.where(grid == 1, hi, lo)


@dataclasses.dataclass(frozen=True)
class View:
    """Where the camera of a row looks from; the same for the row's three tiles."""

    lookat: np.ndarray  # (3,)
    distance: float
    azimuth: float
    elevation: float
    fovy: float  # degrees
    extent: float  # largest side of the framed box, m (sets line widths)


def frame_view(
    lo: np.ndarray, hi: np.ndarray, fovy: float, azimuth: float = AZIMUTH, elevation: float = ELEVATION
) -> View:
    """The camera distance at which the box [lo, hi] fits a square tile with `FRAME_MARGIN` to spare."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    centre = 0.5 * (lo + hi)
    forward, right, up = _camera_axes(azimuth, elevation)
    p = _box_corners(lo, hi) - centre
    tan = np.tan(np.deg2rad(fovy) / 2) / FRAME_MARGIN
    need = np.maximum(np.abs(p @ right), np.abs(p @ up)) / tan - p @ forward
    return View(centre, float(need.max()), azimuth, elevation, fovy, float(np.max(hi - lo)))


def posture_data(gripper: Gripper, model: mujoco.MjModel) -> dict[str, mujoco.MjData]:
    index = gripper.joint_qpos_indices(model)
    return {name: geometry.forward(model, index, gripper.q(s)) for name, s in POSTURES}


def framing_box(gripper: Gripper, model: mujoco.MjModel, datas: dict[str, mujoco.MjData]) -> np.ndarray:
    """(2, 3) box around the gripper's bbox and its geoms at every posture (closing may grow it)."""
    boxes = [np.asarray(gripper.bbox, float)]
    boxes += [geometry.geoms_aabb(model, d, range(model.ngeom)) for d in datas.values()]
    boxes += [np.stack([c - e / 2, c + e / 2]) for e, c in (gripper.open_box, gripper.half_box)]
    boxes = np.stack(boxes)
    return np.stack([boxes[:, 0].min(0), boxes[:, 1].max(0)])


def swept_boxes(gripper: Gripper) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Posture name -> (extents, centre) of the box drawn in that tile."""
    return {"open": gripper.open_box, "half": gripper.half_box}


# ---- MuJoCo backend --------------------------------------------------------------------------
def lit_model(gripper: Gripper) -> mujoco.MjModel:
    """The gripper's model with a light-grey skybox and, when it has no light, a key and a fill light."""
    spec = gripper.spec()
    spec.add_texture(
        name="render_sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
        rgb1=list(BACKGROUND),
        rgb2=list(BACKGROUND),
        width=16,
        height=16,
    )
    model = spec.compile()
    if model.nlight == 0:
        forward, right, _ = _camera_axes(AZIMUTH, ELEVATION)
        key = forward + 0.8 * right - np.array([0, 0, 0.6])  # from above, over the camera's left
        fill = forward - 1.2 * right
        for name, direction, diffuse in (("render_key", key, 0.65), ("render_fill", fill, 0.3)):
            spec.worldbody.add_light(
                name=name,
                type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                dir=list(direction / np.linalg.norm(direction)),
                pos=[0, 0, 1],
                diffuse=[diffuse] * 3,
                specular=[0.15] * 3,
                castshadow=False,
            )
        model = spec.compile()
    model.vis.headlight.ambient[:] = 0.35
    model.vis.headlight.diffuse[:] = 0.35
    model.vis.headlight.specular[:] = 0.05
    return model


def _add_scene_geom(scene: mujoco.MjvScene) -> mujoco.MjvGeom:
    if scene.ngeom >= scene.maxgeom:
        raise GripperError("the render scene is full; raise max_geom")
    geom = scene.geoms[scene.ngeom]
    scene.ngeom += 1
    return geom


def add_box_to_scene(
    scene: mujoco.MjvScene, extents, centre, face_rgba, edge_rgba, edge_radius: float
) -> None:
    """A translucent axis-aligned box with capsule edges, in the scene's world (= base) frame."""
    extents, centre = np.asarray(extents, float), np.asarray(centre, float)
    eye, face = np.eye(3).ravel(), np.asarray(face_rgba, np.float32)
    mujoco.mjv_initGeom(_add_scene_geom(scene), mujoco.mjtGeom.mjGEOM_BOX, extents / 2, centre, eye, face)
    corners = _box_corners(centre - extents / 2, centre + extents / 2)
    for a, b in EDGES:
        geom = _add_scene_geom(scene)
        rgba = np.asarray(edge_rgba, np.float32)
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), eye, rgba)
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, edge_radius, corners[a], corners[b])


class MujocoBackend:
    """Tiles through `mujoco.Renderer` (one GL context per gripper, closed after its row)."""

    name = "mujoco"

    def __init__(self) -> None:
        self.gl = ensure_gl_backend()

    @property
    def label(self) -> str:
        return f"mujoco.Renderer (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')})"

    @staticmethod
    def probe() -> None:
        """Raise if no GL context can be made (so `auto` falls back before any work is done)."""
        ensure_gl_backend()
        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='.1'/></worldbody></mujoco>")
        renderer = mujoco.Renderer(model, 8, 8)
        try:
            renderer.update_scene(mujoco.MjData(model))
            renderer.render()
        finally:
            renderer.close()

    def tiles(self, gripper: Gripper, size: int, draw_boxes: bool) -> list[np.ndarray]:
        model = lit_model(gripper)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, size)
        model.vis.global_.offheight = max(model.vis.global_.offheight, size)
        datas = posture_data(gripper, model)
        lo, hi = framing_box(gripper, model, datas)
        view = frame_view(lo, hi, float(model.vis.global_.fovy))
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = view.lookat
        camera.distance = view.distance
        camera.azimuth, camera.elevation = view.azimuth, view.elevation
        option = mujoco.MjvOption()  # default groups 0-2: visual geoms; imported collision (3) hidden
        boxes = swept_boxes(gripper)
        out = []
        renderer = mujoco.Renderer(model, size, size, max_geom=max(1000, 2 * model.ngeom + 100))
        try:
            for name, _ in POSTURES:
                renderer.update_scene(datas[name], camera=camera, scene_option=option)
                if draw_boxes and name in boxes:
                    face, edge = BOX_STYLE[name]
                    add_box_to_scene(renderer.scene, *boxes[name], face, edge, 0.004 * view.extent)
                out.append(renderer.render().copy())
        finally:
            renderer.close()
        return out


# ---- matplotlib fallback ---------------------------------------------------------------------
class MatplotlibBackend:
    """Tiles as 3-D polygons (convex hull of each collision geom), for machines without OpenGL."""

    name = "matplotlib"
    label = "matplotlib 3-D polygons of the collision geoms (no OpenGL)"

    def tiles(self, gripper: Gripper, size: int, draw_boxes: bool) -> list[np.ndarray]:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection
        from scipy.spatial import ConvexHull, QhullError

        model = gripper.model()
        datas = posture_data(gripper, model)
        lo, hi = framing_box(gripper, model, datas)
        centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * FRAME_MARGIN
        geoms = geometry.collision_geoms(model)
        boxes = swept_boxes(gripper)
        dpi = 100
        out = []
        for name, _ in POSTURES:
            fig = plt.figure(figsize=(size / dpi, size / dpi), dpi=dpi, facecolor=BACKGROUND)
            ax = fig.add_axes((0, 0, 1, 1), projection="3d", facecolor=BACKGROUND)
            ax.set_proj_type("persp", focal_length=1 / np.tan(np.deg2rad(float(model.vis.global_.fovy)) / 2))
            # matplotlib's angles place the eye; MuJoCo's give the viewing direction
            ax.view_init(elev=-ELEVATION, azim=AZIMUTH + 180.0)
            for g in geoms:
                pts = geometry.geom_points(model, datas[name], int(g))
                try:
                    hull = ConvexHull(pts)
                except QhullError:  # flat geom: nothing to draw as a solid
                    continue
                rgba = np.array(model.geom_rgba[g], float)
                rgba[3] = 1.0
                triangles = _outward_triangles(pts, hull)
                ax.add_collection3d(Poly3DCollection(triangles, facecolors=rgba, shade=True))
            if draw_boxes and name in boxes:
                face, edge = BOX_STYLE[name]
                ext, ctr = np.asarray(boxes[name][0]), np.asarray(boxes[name][1])
                corners = _box_corners(ctr - ext / 2, ctr + ext / 2)
                edges = [corners[list(e)] for e in EDGES]
                ax.add_collection3d(Line3DCollection(edges, colors=[edge], linewidths=1.5))
                faces = corners[ConvexHull(corners).simplices]
                ax.add_collection3d(Poly3DCollection(faces, facecolors=[face], edgecolors="none"))
            for axis, c in zip("xyz", centre):
                getattr(ax, f"set_{axis}lim")(c - half, c + half)
            ax.set_box_aspect((1, 1, 1), zoom=1.3)
            ax.set_axis_off()
            fig.canvas.draw()
            out.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
            plt.close(fig)
        return out


def _outward_triangles(points: np.ndarray, hull) -> np.ndarray:
    """Hull facets (F, 3, 3) wound counter-clockwise seen from outside (Qhull's order is arbitrary,
    and matplotlib shades by the winding's normal)."""
    tri = points[hull.simplices]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", normal, hull.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, ::-1]
    return tri


def make_backend(kind: str = "auto"):
    """`mujoco`, `matplotlib` or `auto` (mujoco when a GL context works, else matplotlib)."""
    if kind == "matplotlib":
        return MatplotlibBackend()
    if kind == "mujoco":
        MujocoBackend.probe()
        return MujocoBackend()
    if kind != "auto":
        raise GripperError(f"unknown render backend {kind!r}; choose auto, mujoco or matplotlib")
    try:
        MujocoBackend.probe()
    except Exception:  # noqa: BLE001 - any GL failure means: no OpenGL here
        return MatplotlibBackend()
    return MujocoBackend()


# ---- the sheet -------------------------------------------------------------------------------
def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: fixed-size bitmap font
        return ImageFont.load_default()


def row_label(gripper: Gripper) -> list[str]:
    ext_o, _ = gripper.open_box
    ext_h, _ = gripper.half_box
    mm = lambda v: " x ".join(f"{1000 * x:.0f}" for x in v)  # noqa: E731
    return [
        gripper.name,
        gripper.family,
        f"stroke {1000 * gripper.stroke:.0f} mm, depth {1000 * gripper.depth:.0f} mm",
        f"open box {mm(ext_o)} mm",
        f"half box {mm(ext_h)} mm",
    ]


def _layout(size: int) -> tuple[int, int, int]:
    """(label column width, header height, gap between tiles) in pixels for tiles of `size`."""
    return max(220, int(1.05 * size)), max(24, size // 10), 4


def sheet_shape(n_rows: int, size: int) -> tuple[int, int]:
    """(width, height) in pixels of a sheet of `n_rows` grippers with square tiles of `size`."""
    label_w, header_h, pad = _layout(size)
    return label_w + len(POSTURES) * (size + pad) + pad, header_h + n_rows * (size + pad) + pad


def compose_sheet(rows: Sequence[tuple[list[str], list[np.ndarray]]], size: int):
    """A PIL image: a header with the column names, then per row a text label and its tiles."""
    from PIL import Image, ImageDraw

    label_w, header_h, pad = _layout(size)
    big, small = _font(max(11, size // 16)), _font(max(9, size // 22))
    width, height = sheet_shape(len(rows), size)
    sheet = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(sheet)
    for j, (name, s) in enumerate(POSTURES):
        text = f"{name} (s={s:g})" + (f"  box: {name}" if name in BOX_STYLE else "")
        draw.text((label_w + j * (size + pad) + pad + 4, header_h // 4), text, fill="black", font=big)
    for i, (lines, tiles) in enumerate(rows):
        y = header_h + i * (size + pad)
        draw.text((6, y + 6), lines[0], fill="black", font=big)
        line_h = max(12, size // 14)
        for k, line in enumerate(lines[1:]):
            draw.text((6, y + 10 + line_h * (k + 1.3)), line, fill=(60, 60, 60), font=small)
        for j, tile in enumerate(tiles):
            sheet.paste(Image.fromarray(np.ascontiguousarray(tile)), (label_w + j * (size + pad) + pad, y))
    return sheet


@dataclasses.dataclass(frozen=True)
class SheetResult:
    path: Path
    backend: str
    n_grippers: int
    width: int
    height: int
    wall_s: float
    render_s: float  # tiles only, without building the grippers


def render_sheet(
    grippers: Iterable[Gripper],
    out: str | os.PathLike,
    *,
    size: int = 256,
    draw_boxes: bool = True,
    backend: str = "auto",
) -> SheetResult:
    """Render the contact sheet of `grippers` into the PNG `out`. `size`: pixels per square tile."""
    if size < 16:
        raise GripperError(f"tile size must be at least 16 pixels, got {size}")
    start = time.perf_counter()
    grippers = list(grippers)
    if not grippers:
        raise GripperError("no grippers to render")
    engine = make_backend(backend)
    rows, render_s = [], 0.0
    for gripper in grippers:
        t0 = time.perf_counter()
        tiles = engine.tiles(gripper, size, draw_boxes)
        render_s += time.perf_counter() - t0
        rows.append((row_label(gripper), tiles))
    sheet = compose_sheet(rows, size)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.png")
    sheet.save(tmp)
    tmp.replace(out)
    return SheetResult(
        out, engine.label, len(grippers), sheet.width, sheet.height, time.perf_counter() - start, render_s
    )


# ---- gripper selection for the CLI -----------------------------------------------------------
def select_grippers(
    families: Sequence[str], seeds: Sequence[int], real: Sequence[str]
) -> tuple[list[Gripper], list[str]]:
    """Procedural grippers (family x seed) and real ones (`["all"]` for every shipped one).

    Returns (grippers, notes): a note says what could not be loaded and why.
    """
    grippers = [generate(f, s) for f in families for s in seeds]
    notes = []
    names = list(real_gripper_names()) if list(real) == ["all"] else list(real)
    for name in names:
        try:
            grippers.append(real_gripper(name))
        except Exception as err:  # noqa: BLE001 - one broken asset should not cost the sheet
            notes.append(f"real gripper {name!r} not drawn: {type(err).__name__}: {err}")
    return grippers, notes
