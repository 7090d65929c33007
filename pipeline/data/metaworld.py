"""MetaWorld v3 environments: construction, cameras, rendering, segmentation by name, experts (docs/design.md §3).

Used by the `demos` stage and, unchanged, by closed-loop evaluation, so that both see the same
seeds, cameras and render settings. Import diffusers (if a caller needs it) before this module:
the other order crashed with a segmentation fault (docs/design.md §3).
"""

from __future__ import annotations

import copy
import multiprocessing.util
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless OpenGL; must be set before mujoco is imported

from dataclasses import dataclass  # noqa: E402
from typing import Any  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from metaworld.env_dict import ALL_V3_ENVIRONMENTS  # noqa: E402
from metaworld.policies import ENV_POLICY_MAP  # noqa: E402

from pipeline.data.camera import pixel_to_world, world_to_pixel  # noqa: E402, F401  (re-exported)
from pipeline.errors import ConfigError  # noqa: E402

TASKS: tuple[str, ...] = tuple(ALL_V3_ENVIRONMENTS)  # the 50 MetaWorld v3 environment names
# every camera of the Sawyer scene (the same in all 50 models); corner, corner2, corner3 are AVDC's
CAMERAS: tuple[str, ...] = ("topview", "corner", "corner2", "corner3", "corner4", "behindGripper",
                            "gripperPOV")

SEG_OTHER, SEG_OBJECT, SEG_GRIPPER = 0, 1, 2  # segmentation ids
GRIPPER_BODY = "hand"  # its subtree holds both claws and finger pads

# Per task: the body (or, for a nameless body, the geom) whose subtree is the task object, i.e. the
# part the gripper moves (segmentation id 1), and the AVDC-style instruction of its demos.
TASK_TABLE: dict[str, tuple[str, str]] = {
    "assembly-v3": ("RoundNut", "put the nut on the peg"),
    "basketball-v3": ("bsktball", "put the ball into the hoop"),
    "bin-picking-v3": ("obj", "move the block into the other bin"),
    "box-close-v3": ("boxbodytop", "close the box with its lid"),
    "button-press-topdown-v3": ("button", "press the button from the top"),
    "button-press-topdown-wall-v3": ("button", "press the button from the top behind the wall"),
    "button-press-v3": ("button", "press the button"),
    "button-press-wall-v3": ("button", "press the button behind the wall"),
    "coffee-button-v3": ("cmbutton", "press the button of the coffee machine"),
    "coffee-pull-v3": ("obj", "pull the mug from the coffee machine"),
    "coffee-push-v3": ("obj", "push the mug under the coffee machine"),
    "dial-turn-v3": ("dial", "turn the dial"),
    "disassemble-v3": ("RoundNut", "take the nut off the peg"),
    "door-close-v3": ("door_link", "close the door"),
    "door-lock-v3": ("lock_link", "lock the door"),
    "door-open-v3": ("door_link", "open the door"),
    "door-unlock-v3": ("lock_link", "unlock the door"),
    "drawer-close-v3": ("drawer_link", "close the drawer"),
    "drawer-open-v3": ("drawer_link", "open the drawer"),
    "faucet-close-v3": ("faucet_link2", "close the faucet"),
    "faucet-open-v3": ("faucet_link2", "open the faucet"),
    "hammer-v3": ("hammerbody", "hammer the nail into the wall"),
    "hand-insert-v3": ("obj", "put the block into the hole"),
    "handle-press-side-v3": ("handle_link", "press the handle down from the side"),
    "handle-press-v3": ("handle_link", "press the handle down"),
    "handle-pull-side-v3": ("handle_link", "pull the handle up from the side"),
    "handle-pull-v3": ("handle_link", "pull the handle up"),
    "lever-pull-v3": ("lever_link1", "pull the lever up"),
    "peg-insert-side-v3": ("peg", "insert the peg into the hole from the side"),
    "peg-unplug-side-v3": ("plug1", "unplug the peg"),
    "pick-out-of-hole-v3": ("obj", "pick the puck out of the hole"),
    "pick-place-v3": ("obj", "pick up the puck and place it at the goal"),
    "pick-place-wall-v3": ("obj", "pick up the puck and place it behind the wall"),
    "plate-slide-back-side-v3": ("puck", "slide the plate out of the cabinet to the side"),
    "plate-slide-back-v3": ("puck", "slide the plate out of the cabinet"),
    "plate-slide-side-v3": ("puck", "slide the plate into the cabinet from the side"),
    "plate-slide-v3": ("puck", "slide the plate into the cabinet"),
    "push-back-v3": ("obj", "push the puck back to the goal"),
    "push-v3": ("obj", "push the puck to the goal"),
    "push-wall-v3": ("obj", "push the puck around the wall to the goal"),
    "reach-v3": ("obj", "reach the goal"),
    "reach-wall-v3": ("obj", "reach the goal behind the wall"),
    "shelf-place-v3": ("obj", "put the block on the shelf"),
    "soccer-v3": ("soccer_ball", "kick the ball into the goal"),
    "stick-pull-v3": ("stick", "pull the thermos with the stick"),  # the tool, not the thermos
    "stick-push-v3": ("stick", "push the thermos with the stick"),  # the tool, not the thermos
    "sweep-into-v3": ("obj", "sweep the puck into the hole"),
    "sweep-v3": ("obj", "sweep the puck off the table"),
    "window-close-v3": ("windowb_a", "close the window"),
    "window-open-v3": ("windowb_a", "open the window"),
}
OBJECT_NAMES = {task: obj for task, (obj, _) in TASK_TABLE.items()}
INSTRUCTIONS = {task: text for task, (_, text) in TASK_TABLE.items()}


def check_task(task: str, where: str = "task") -> str:
    """`task` if it is a MetaWorld v3 env name; else a one-line ConfigError naming `where` and the choices."""
    if task not in TASKS:
        raise ConfigError(f"{where}: unknown MetaWorld task '{task}'; allowed: {', '.join(TASKS)}")
    return task


def check_camera(camera: str, where: str = "camera") -> str:
    if camera not in CAMERAS:
        raise ConfigError(f"{where}: unknown MetaWorld camera '{camera}'; allowed: {', '.join(CAMERAS)}")
    return camera


@dataclass
class MetaWorldEnv:
    """One seeded, goal-observable MetaWorld env with the camera it is rendered from."""

    task: str
    camera: str
    seed: int
    resolution: int
    env: Any  # the metaworld SawyerXYZEnv
    object_name: str
    seg_lut: np.ndarray  # uint8 (ngeom,): segmentation id of every geom

    @property
    def model(self) -> mujoco.MjModel:
        return self.env.model

    @property
    def data(self) -> mujoco.MjData:
        return self.env.data

    def reset(self) -> np.ndarray:
        """Reset to this seed's object and goal positions (frozen at construction); returns the obs (39,)."""
        obs, _ = self.env.reset()
        return obs

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """Returns (obs, reward, success, truncated)."""
        obs, reward, _, truncated, info = self.env.step(action)
        return obs, float(reward), bool(info["success"]), bool(truncated)


def _subtree_ids(model: mujoco.MjModel, name: str) -> set[int]:
    """Ids of the bodies in the subtree of the body `name` (or of the body that owns geom `name`)."""
    try:
        root = model.body(name).id
    except KeyError:
        try:
            root = int(model.geom_bodyid[model.geom(name).id])
        except KeyError:
            raise ConfigError(f"MetaWorld model has no body or geom named '{name}'; fix TASK_TABLE") from None
    ids = {root}
    for b in range(root + 1, model.nbody):  # MuJoCo numbers a parent before its children
        if int(model.body_parentid[b]) in ids:
            ids.add(b)
    return ids


def segmentation_lut(model: mujoco.MjModel, object_name: str) -> np.ndarray:
    """uint8 (ngeom,): 1 for geoms of the object's subtree, 2 for the gripper's, 0 for the rest."""
    body_seg = np.zeros(model.nbody, np.uint8)
    body_seg[list(_subtree_ids(model, object_name))] = SEG_OBJECT
    body_seg[list(_subtree_ids(model, GRIPPER_BODY))] = SEG_GRIPPER
    return body_seg[model.geom_bodyid]


_compiled: dict[str, mujoco.MjModel] = {}  # XML path -> its model as compiled, copied for every env built from it
_classes: dict[str, type] = {}


def _env_class(task: str) -> type:
    """The task's MetaWorld class, its XML compiled once per process (0.2 s a time here) and copied per env: a
    copy (mj_copyModel) is the compiled model bit for bit, so every env simulates as with its own compile."""
    if task not in _classes:
        base = ALL_V3_ENVIRONMENTS[task]

        def _initialize_simulation(self: Any) -> tuple[mujoco.MjModel, mujoco.MjData]:
            # gymnasium's MujocoEnv._initialize_simulation, with the compiled model cached
            if self.fullpath not in _compiled:
                _compiled[self.fullpath] = mujoco.MjModel.from_xml_path(self.fullpath)
            model = copy.copy(_compiled[self.fullpath])
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
            model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
            return model, mujoco.MjData(model)

        # the same name: metaworld reads its task name from the class's
        _classes[task] = type(base.__name__, (base,), {"_initialize_simulation": _initialize_simulation})
    return _classes[task]


def make_env(task: str, camera: str, seed: int, resolution: int) -> MetaWorldEnv:
    """Build `task` with object and goal positions drawn from `seed` alone (docs/design.md §3)."""
    check_task(task)
    check_camera(camera)
    env = _env_class(task)(render_mode="rgb_array", camera_name=camera, width=resolution, height=resolution)
    # the goal-observable initialiser of metaworld.env_dict, with the seed set before the first draw
    env._partially_observable = False
    env.__dict__.pop("sawyer_observation_space", None)  # cached bounds depend on _partially_observable
    env.seeded_rand_vec = True  # draw positions from env.np_random, not the global np.random
    env.seed(seed)
    env._freeze_rand_vec = False
    env._set_task_called = True
    env.reset()
    env._freeze_rand_vec = True  # every later reset() returns to these positions
    name = OBJECT_NAMES[task]
    return MetaWorldEnv(task, camera, seed, resolution, env, name, segmentation_lut(env.model, name))


def expert(task: str) -> Any:
    """The scripted MetaWorld policy of `task`; `expert(task).get_action(obs)` gives a 4-d action."""
    return ENV_POLICY_MAP[check_task(task)]()


# --- rendering: one mujoco.Renderer (one OpenGL context) per task and process ----------------------------

def make_renderer(model: mujoco.MjModel, resolution: int) -> mujoco.Renderer:
    """The fast render settings, identical for data collection and evaluation (docs/design.md §3)."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, resolution)
    model.vis.global_.offheight = max(model.vis.global_.offheight, resolution)
    model.vis.quality.offsamples = 0  # no multisampling: 2.3× faster in llvmpipe (20 → 9 ms at 64²)
    renderer = mujoco.Renderer(model, resolution, resolution)
    off = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX)
    for flag in off:
        renderer.scene.flags[flag] = False
    return renderer


def _scene_option() -> mujoco.MjvOption:
    opt = mujoco.MjvOption()
    opt.sitegroup[:] = 0  # no sites: goal markers and end-effector dots are not scene objects
    return opt


# One renderer per (task, resolution) and process, the most recent MAX_RENDERERS kept: every env of a task is built
# from the same XML, so their meshes, textures and materials (the renderer's OpenGL context) are the same and one
# renderer draws any of them once its scene is rebuilt from that env's own model and data. Making a renderer took
# 0.5–1.7 s here (one per episode was a third of a demo's time); the frames are byte-identical (tests/test_demos.py).
MAX_RENDERERS = 12
_renderers: dict[tuple[str, int], mujoco.Renderer] = {}


def renderer_for(menv: MetaWorldEnv) -> mujoco.Renderer:
    """This process's renderer of menv's task at its resolution (made on first use, kept until closed)."""
    key = (menv.task, menv.resolution)
    renderer = _renderers.pop(key, None)  # popped and put back: the dict's order is the order of last use
    if renderer is not None and renderer.model.ngeom != menv.model.ngeom:
        raise RuntimeError(f"{menv.task}: a renderer of another model structure under the same key")
    if renderer is None:
        if len(_renderers) >= MAX_RENDERERS:
            _renderers.pop(next(iter(_renderers))).close()  # the least recently used
        renderer = make_renderer(menv.model, menv.resolution)
    _renderers[key] = renderer
    return renderer


def close_renderer() -> None:
    """Free every renderer of this process (before the process exits)."""
    for renderer in _renderers.values():
        renderer.close()
    _renderers.clear()


def close_renderers_at_exit() -> None:
    """In a worker process: free its renderers when it exits (multiprocessing runs its finalizers then)."""
    multiprocessing.util.Finalize(None, close_renderer, exitpriority=10)


def update_scene(r: mujoco.Renderer, model: mujoco.MjModel, data: mujoco.MjData, camera: str) -> None:
    """Rebuild r's scene from `model` and `data` seen from `camera` (Renderer.update_scene with the env's own
    model, which may be another model of the XML r was made from)."""
    cam = mujoco.MjvCamera()
    cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, model.camera(camera).id
    mujoco.mjv_updateScene(model, data, _scene_option(), None, cam, mujoco.mjtCatBit.mjCAT_ALL, r.scene)


def render_frame(r: mujoco.Renderer, data: mujoco.MjData, camera: str, flip: bool = True,
                 model: mujoco.MjModel | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb uint8 HxWx3, depth float32 HxW metres along the optical axis, geom id int16 HxW, -1 where no
    geom) of `camera` now, with renderer `r` (see make_renderer) and data's model (default: r's).
    flip=True: np.flipud, AVDC's orientation."""
    update_scene(r, model or r.model, data, camera)
    rgb = r.render()
    r.enable_depth_rendering()
    depth = r.render().astype(np.float32)
    r.disable_depth_rendering()
    r.enable_segmentation_rendering()
    ids = r.render()  # (H, W, 2) = [object id, object type]; -1 where no object
    r.disable_segmentation_rendering()
    geom = np.where(ids[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), ids[..., 0], -1).astype(np.int16)
    if flip:
        rgb, depth, geom = np.flipud(rgb), np.flipud(depth), np.flipud(geom)
    return np.ascontiguousarray(rgb), np.ascontiguousarray(depth), np.ascontiguousarray(geom)


def render_with_geoms(menv: MetaWorldEnv, flip: bool = True
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(rgb, depth, seg uint8 0 other / 1 object / 2 gripper, geom id int16 with -1 for none) now."""
    rgb, depth, geom = render_frame(renderer_for(menv), menv.data, menv.camera, flip, menv.model)
    seg = np.where(geom >= 0, menv.seg_lut[np.clip(geom, 0, None)], SEG_OTHER).astype(np.uint8)
    return rgb, depth, seg, geom


def render_rgb(menv: MetaWorldEnv, flip: bool = True) -> np.ndarray:
    """The RGB frame alone (uint8 HxWx3), as render() draws it: what a pixel policy sees each step."""
    r = renderer_for(menv)
    update_scene(r, menv.model, menv.data, menv.camera)
    rgb = r.render()
    return np.ascontiguousarray(np.flipud(rgb) if flip else rgb)


def render(menv: MetaWorldEnv, flip: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb uint8 HxWx3, depth float32 HxW metres along the optical axis, seg uint8 HxW) now.

    flip=True turns the frame upside down (np.flipud) into AVDC's orientation (docs/design.md §3).
    Pixels that see no geometry read the far clipping distance (about 117 m in these scenes).
    """
    return render_with_geoms(menv, flip)[:3]


def geom_poses(data: mujoco.MjData) -> np.ndarray:
    """(ngeom, 3, 4) float64 [R | t] of every geom in world coordinates now (for exact flow, §6 Flow)."""
    return np.concatenate([data.geom_xmat.reshape(-1, 3, 3), data.geom_xpos[:, :, None]], axis=2)


def camera_matrices(menv: MetaWorldEnv, camera: str | None = None,
                    resolution: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(K 3x3, cam_to_world 4x4) of the flipped image of `camera` (default: the env's) at the current state."""
    camera = check_camera(camera or menv.camera)
    return camera_frame(menv.model, menv.data, camera, resolution or menv.resolution)


def camera_frame(model: mujoco.MjModel, data: mujoco.MjData, camera: str, res: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(K 3x3, cam_to_world 4x4) of the flipped res×res image of `camera` at the current state.

    Pixel (u, v) = column, row of the flipped frame, pixel centres at integers; a camera point
    p = (x, y, z) with z > 0 the depth projects to (u, v) = (K @ p)[:2] / z. The columns of
    cam_to_world are x = MuJoCo camera x (right), y = MuJoCo camera y (down in the flipped frame),
    z = -MuJoCo camera z (forward): flipud mirrors the image, so this frame is left-handed (det -1);
    its inverse is still [R.T, -R.T t].
    """
    cam = data.camera(camera)
    fovy = float(model.camera(camera).fovy[0])
    f = 0.5 * res / np.tan(np.deg2rad(fovy) / 2)  # square pixels, fovy spans the image height
    c = (res - 1) / 2
    K = np.array([[f, 0, c], [0, f, c], [0, 0, 1]], np.float64)
    R = cam.xmat.reshape(3, 3) @ np.diag([1.0, 1.0, -1.0])
    cam_to_world = np.eye(4)
    cam_to_world[:3, :3], cam_to_world[:3, 3] = R, cam.xpos
    return K, cam_to_world
