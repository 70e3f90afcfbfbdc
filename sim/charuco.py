"""The simulated top camera's view of a ChArUco board lying on the table: ground truth for the
real cell's camera-to-table calibration (real/charuco.py).

The board is a textured plane a hair above the table, added to the cell's own MJCF through
build_mjcf's `assets`/`props`; the cloth, arms and pads are hidden in the render. Rendering at
a higher resolution than the cell's 256 px and mapping the result with
`Calibration.resized` is how a real camera's full frame relates to the cell's image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from flatcell.calibration import Calibration
from real.charuco import CharucoBoard, board_image
from sim.fabrics import fabric as get_fabric
from sim.scene import CAMERA_FOVY_DEG, GROUP_CLOTH, SceneConfig, build_mjcf

GROUP_BOARD = 3
DEFAULT_BOARD = CharucoBoard()
BOARD_THICKNESS_M = 0.0005  # a card on the table: clear of the table plane for the depth test


@dataclass(frozen=True)
class BoardView:
    image: np.ndarray  # H×W×3 uint8 RGB from the "top" camera
    calibration: Calibration  # the camera's exact calibration at this size (table_z = 0)
    origin: tuple[float, float, float]  # world position of ChArUco corner 0


def centred_origin(spec: CharucoBoard, z: float = BOARD_THICKNESS_M) -> tuple[float, float, float]:
    """Corner 0's world position when the board is centred on the table under the camera."""
    w, h = spec.size_m
    return (-w / 2 + spec.square_m, h / 2 - spec.square_m, z)


def board_mjcf(spec: CharucoBoard, origin: tuple[float, float, float],
               px_per_square: int = 120) -> tuple[str, str, bytes]:
    """(asset XML, worldbody XML, PNG bytes of the texture "charuco.png") for build_mjcf."""
    margin_px = px_per_square // 2
    png = cv2.imencode(".png", board_image(spec, px_per_square, margin_px))[1].tobytes()
    _, b = spec.board_to_world(origin)  # world of the board frame's origin: its top-left corner
    w, h = spec.size_m
    margin_m = margin_px * spec.square_m / px_per_square
    cx, cy = b[0] + w / 2, b[1] - h / 2  # the board's x is world +x, its y world −y
    assets = ('<texture name="charuco" type="2d" file="charuco.png"/>'
              '<material name="charuco" texture="charuco" texrepeat="1 1" specular="0" '
              'shininess="0" reflectance="0"/>')
    props = (f'<geom name="charuco" type="plane" material="charuco" group="{GROUP_BOARD}" '
             f'size="{w / 2 + margin_m} {h / 2 + margin_m} 0.01" pos="{cx} {cy} {origin[2]}" '
             'contype="0" conaffinity="0"/>')
    return assets, props, png


def render_board(spec: CharucoBoard = DEFAULT_BOARD, *,
                 origin: tuple[float, float, float] | None = None, size: int = 1024,
                 px_per_square: int = 120) -> BoardView:
    """Render the board from the cell's top camera at size×size (the cell's camera, higher
    resolution: the same field of view)."""
    origin = centred_origin(spec) if origin is None else origin
    assets, props, png = board_mjcf(spec, origin, px_per_square)
    xml = build_mjcf(get_fabric("I"), SceneConfig(image_size=size), assets=assets, props=props)
    model = mujoco.MjModel.from_xml_string(xml, assets={"charuco.png": png})
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    vis = mujoco.MjvOption()
    vis.geomgroup[:] = 0
    vis.geomgroup[GROUP_CLOTH] = 1  # the table
    vis.geomgroup[GROUP_BOARD] = 1
    vis.flexgroup[:] = 0  # no cloth
    with mujoco.Renderer(model, size, size) as renderer:
        renderer.update_scene(data, "top", scene_option=vis)
        image = renderer.render().copy()
    cam = model.camera("top").id
    cal = Calibration.from_mujoco_camera(data.cam_xpos[cam], data.cam_xmat[cam], CAMERA_FOVY_DEG,
                                         size, size)
    x0, y0, z0 = (float(v) for v in origin)
    return BoardView(image=image, calibration=cal, origin=(x0, y0, z0))
