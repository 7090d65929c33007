"""LTM-H, the hand-crafted System 1 of LangToMo (thesis §6.5.5): rigid fit, pixel tracking, state machine and a
closed-loop check on MetaWorld with the exact future motion as the flow."""

import mujoco
import numpy as np
import pytest
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from pipeline.data import metaworld as mw
from pipeline.data.camera import pixel_to_world, world_to_pixel
from pipeline.flow.exact import exact_flow
from pipeline.langtomo.handcrafted import (
    HandcraftedConfig,
    HandcraftedSystem1,
    _motion,
    fit_rigid_transform,
    reprojection_jacobian,
    track_pixels,
)

pytestmark = pytest.mark.filterwarnings("ignore:Constant\\(s\\) may be too high")  # the scripted experts' gains


@pytest.fixture(autouse=True)
def _free_gl_context():
    yield
    mw.close_renderer()


# --- geometry ---------------------------------------------------------------------------------------------

def test_rigid_fit_recovers_a_known_motion_despite_noise_and_outliers():
    K, cam_to_world = mw.camera_matrices(mw.make_env("door-open-v3", "corner", 0, 64), resolution=128)
    rng = np.random.default_rng(0)
    n = 60
    points = pixel_to_world(rng.uniform(20, 108, (n, 2)), rng.uniform(0.9, 1.3, n), K, cam_to_world)
    R_true = Rotation.from_rotvec(np.deg2rad(10) * np.array([1, 2, 3]) / np.sqrt(14)).as_matrix()
    t_true = np.array([0.03, -0.02, 0.04])
    pixels = world_to_pixel(points @ R_true.T + t_true, K, cam_to_world)[0] + rng.normal(0, 0.2, (n, 2))
    outliers = rng.choice(n, n // 5, replace=False)
    pixels[outliers] += rng.uniform(10, 30, (len(outliers), 2)) * rng.choice([-1, 1], (len(outliers), 2))
    R, t, inliers = fit_rigid_transform(points, pixels, K, cam_to_world, seed=0)
    assert np.rad2deg(Rotation.from_matrix(R @ R_true.T).magnitude()) < 1.0
    assert np.linalg.norm(t - t_true) < 0.005
    assert (~inliers[outliers]).mean() >= 0.9 and inliers[np.setdiff1d(np.arange(n), outliers)].mean() >= 0.9
    again = fit_rigid_transform(points, pixels, K, cam_to_world, seed=0)
    assert np.array_equal(again[0], R) and np.array_equal(again[2], inliers)  # deterministic for a seed


def test_reprojection_jacobian_matches_central_differences():
    K, cam_to_world = mw.camera_matrices(mw.make_env("door-open-v3", "corner", 0, 64), resolution=128)
    rng = np.random.default_rng(1)
    points = pixel_to_world(rng.uniform(20, 108, (7, 2)), rng.uniform(0.9, 1.3, 7), K, cam_to_world)
    centre, x = points.mean(0), np.array([0.1, -0.2, 0.15, 0.02, -0.01, 0.03])

    def uv(y):
        R, t = _motion(y, centre)
        return world_to_pixel(points @ R.T + t, K, cam_to_world)[0].ravel()

    eps = 1e-6
    numeric = np.stack([(uv(x + eps * e) - uv(x - eps * e)) / (2 * eps) for e in np.eye(6)], axis=1)
    analytic = reprojection_jacobian(x, centre, points, K, cam_to_world)
    assert analytic.shape == (14, 6) and np.abs(analytic).max() > 10
    assert np.allclose(analytic, numeric, rtol=1e-5, atol=1e-4)


def test_rigid_fit_needs_four_points():
    K, cam_to_world = np.diag([80.0, 80.0, 1.0]), np.eye(4)
    with pytest.raises(ValueError, match="at least 4"):
        fit_rigid_transform(np.ones((3, 3)), np.zeros((3, 2)), K, cam_to_world)


def test_track_pixels_constant_and_linear_flow():
    pixels = np.array([[0.0, 0.0], [3.0, 5.0], [7.0, 7.0], [2.5, 4.25]])
    flow = np.broadcast_to(np.array([1.5, -2.0], np.float32), (8, 8, 2))
    assert np.allclose(track_pixels(pixels, flow), pixels + [1.5, -2.0])
    v, u = np.mgrid[0:8, 0:8].astype(np.float64)
    linear = np.stack([0.5 * u + 0.1 * v, -0.3 * u + 2.0 * v + 1.0], axis=2)  # bilinear sampling is exact on it
    p = np.array([[2.5, 4.25]])
    assert np.allclose(track_pixels(p, linear), p + [[0.5 * 2.5 + 0.1 * 4.25, -0.3 * 2.5 + 2.0 * 4.25 + 1.0]])


def test_object_pixels_lift_onto_the_object():
    menv = mw.make_env("push-v3", "corner", 0, 64)
    obs = menv.reset()
    _, depth, seg, _ = mw.render_with_geoms(menv)
    K, cam_to_world = mw.camera_matrices(menv)
    v, u = np.nonzero(seg == mw.SEG_OBJECT)
    points = pixel_to_world(np.stack([u, v], 1), depth[v, u], K, cam_to_world)
    # the puck is 2 cm in radius: its visible surface lies around the centre obs[4:7]
    assert len(points) >= 3 and np.linalg.norm(points.mean(0) - obs[4:7]) < 0.02
    assert np.all(np.linalg.norm(points - obs[4:7], axis=1) < 0.04)


def test_bad_config_is_rejected():
    with pytest.raises(ValidationError):
        HandcraftedConfig(track="wrist")
    with pytest.raises(ValidationError):
        HandcraftedConfig(unknown=1)


# --- the state machine on a synthetic scene ---------------------------------------------------------------

def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    cam_to_world = np.eye(4)
    cam_to_world[:3, :3], cam_to_world[:3, 3] = np.stack([x, np.cross(z, x), z], 1), eye  # y: down in the image
    return cam_to_world


def _square_scene(motion: np.ndarray, res: int = 64):
    """Depth, seg and exact flow of a 10 cm square on the table (z = 5 cm) that moves by `motion`."""
    K = np.array([[80.0, 0, (res - 1) / 2], [0, 80.0, (res - 1) / 2], [0, 0, 1]])
    cam_to_world = _look_at(np.array([0.8, 0.0, 0.8]), np.array([0.0, 0.6, 0.05]))
    v, u = np.mgrid[0:res, 0:res]
    uv = np.stack([u.ravel(), v.ravel()], 1).astype(np.float64)
    rays = pixel_to_world(uv, np.ones(len(uv)), K, cam_to_world) - cam_to_world[:3, 3]
    depth = (0.05 - cam_to_world[2, 3]) / rays[:, 2]  # the plane z = 5 cm along each ray
    points = pixel_to_world(uv, depth, K, cam_to_world)
    on = (np.abs(points[:, 0]) < 0.05) & (np.abs(points[:, 1] - 0.6) < 0.05)
    flow = np.where(on[:, None], world_to_pixel(points + motion, K, cam_to_world)[0] - uv, 0.0)
    seg = np.where(on, mw.SEG_OBJECT, 0).astype(np.uint8)
    return flow.reshape(res, res, 2), depth.reshape(res, res), seg.reshape(res, res), K, cam_to_world


def _run(sys1: HandcraftedSystem1, hand: np.ndarray, steps: int) -> tuple[np.ndarray, list[str], list[float]]:
    """A kinematic hand that moves by action / 100 m per step, as MetaWorld scales it."""
    phases, efforts = [], []
    for _ in range(steps):
        a = sys1.act(np.concatenate([hand, [1.0], [0.0, 0.6, 0.05]]))
        assert a.dtype == np.float32 and a.shape == (4,) and np.all(np.abs(a) <= 1)
        hand = hand + a[:3] / 100
        phases.append(sys1.phase)
        efforts.append(float(a[3]))
    return hand, phases, efforts


def test_a_planned_lift_is_grasped_and_carried():
    flow, depth, seg, K, cam_to_world = _square_scene(np.array([0.0, 0.0, 0.15]))
    sys1 = HandcraftedSystem1(HandcraftedConfig(track="object"))
    hand = np.array([0.0, 0.4, 0.2])
    sys1.plan(flow, depth, seg, K, cam_to_world, np.concatenate([hand, np.zeros(36)]))
    assert sys1.mode == "grasp" and np.allclose(sys1.contact, [0.0, 0.6, 0.05], atol=0.01)
    assert np.allclose(sys1.subgoals[-1], sys1.contact + [0.0, 0.0, 0.15], atol=0.005)
    hand, phases, efforts = _run(sys1, hand, 120)
    assert [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p] == ["approach", "descend", "close",
                                                                                  "carry"]
    closed = np.array(efforts) > 0
    assert closed.any() and not closed[:phases.index("close")].any() and closed[phases.index("close"):].all()
    assert np.linalg.norm(hand - sys1.subgoals[-1]) < 0.01
    # a new plan that still sees the square on the table: the hand is not holding it, so it goes back for it
    sys1.plan(flow, depth, seg, K, cam_to_world, np.concatenate([hand, np.zeros(36)]))
    assert sys1.mode == "grasp" and sys1.phase == "approach" and len(sys1.path) == 4


def test_a_planned_slide_is_pushed_from_behind_with_the_gripper_open():
    flow, depth, seg, K, cam_to_world = _square_scene(np.array([0.0, 0.06, 0.0]))
    sys1 = HandcraftedSystem1(HandcraftedConfig(track="object"))
    hand = np.array([0.0, 0.4, 0.2])
    sys1.plan(flow, depth, seg, K, cam_to_world, np.concatenate([hand, np.zeros(36)]))
    assert sys1.mode == "push" and np.allclose(sys1.contact, [0.0, 0.6 - 0.03, 0.05], atol=0.01)
    start = hand
    hand, phases, efforts = _run(sys1, hand, 120)
    assert phases[-1] == "carry" and max(efforts) == -1.0
    assert np.linalg.norm(hand - (sys1.contact + [0.0, 0.06, 0.0])) < 0.01
    # replanning while the hand comes down next to the square: it engages where it is and moves with the square
    sys1.reset()
    sys1.plan(flow, depth, seg, K, cam_to_world, np.concatenate([start, np.zeros(36)]))
    hand, centre = start, sys1.path[0]
    for _ in range(100):
        if sys1.phase == "descend" and np.linalg.norm(hand - centre) < 0.05:
            break
        hand = _run(sys1, hand, 1)[0]
    sys1.plan(flow, depth, seg, K, cam_to_world, np.concatenate([hand, np.zeros(36)]))
    assert sys1.phase == "carry" and np.allclose(sys1.subgoals[-1], hand + [0.0, 0.06, 0.0], atol=0.005)


def test_a_still_hand_asks_for_replans_until_they_run_out_and_an_empty_mask_keeps_the_plan():
    cfg = HandcraftedConfig(replan_still_steps=5, max_replans=2)
    sys1 = HandcraftedSystem1(cfg)
    h = 16
    nothing = (np.zeros((h, h, 2)), np.ones((h, h)), np.zeros((h, h), np.uint8), np.diag([20.0, 20.0, 1]), np.eye(4))
    obs = np.zeros(39)
    sys1.plan(*nothing, obs)
    sys1.act(obs)  # the first step has no previous hand position to be still against
    for replan in range(3):
        asked = []
        for _ in range(cfg.replan_still_steps):
            assert np.array_equal(sys1.act(obs), [0, 0, 0, -1])  # no plan: hold still, gripper open
            asked.append(sys1.needs_replan())
        assert asked == [False] * (cfg.replan_still_steps - 1) + [replan < cfg.max_replans]
        sys1.plan(*nothing, obs)
    assert sys1.replans == 3 and sys1.mode is None


# --- closed loop on MetaWorld with the exact future motion ------------------------------------------------

STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def _expert_lookahead(menv: mw.MetaWorldEnv, obs: np.ndarray, k: int = 8):
    """Exact flow of the scripted expert's next k steps from this frame; the env is restored to now after."""
    state = np.empty(mujoco.mj_stateSize(menv.model, STATE))
    mujoco.mj_getState(menv.model, menv.data, state, STATE)
    steps_taken = menv.env.curr_path_length  # MetaWorld truncates episodes by it
    _, depth, seg, geom = mw.render_with_geoms(menv)
    K, cam1 = mw.camera_matrices(menv)
    poses1 = mw.geom_poses(menv.data)
    policy, future = mw.expert(menv.task), obs
    for _ in range(k):
        future = menv.step(policy.get_action(future))[0]
    depth2 = mw.render_with_geoms(menv)[1]
    flow, _ = exact_flow(depth, geom, poses1, cam1, depth2, mw.geom_poses(menv.data), mw.camera_matrices(menv)[1], K)
    mujoco.mj_setState(menv.model, menv.data, state, STATE)
    mujoco.mj_forward(menv.model, menv.data)
    menv.env.curr_path_length = steps_taken
    return flow, depth, seg, K, cam1, future


def _act(menv: mw.MetaWorldEnv, sys1: HandcraftedSystem1, obs: np.ndarray, steps: int) -> list[np.ndarray]:
    observations = [obs]
    for _ in range(steps):
        a = sys1.act(observations[-1])
        assert a.dtype == np.float32 and a.shape == (4,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1)
        observations.append(menv.step(a)[0])
    return observations


def test_object_tracking_moves_the_hand_toward_the_button():
    menv = mw.make_env("button-press-topdown-v3", "corner", 0, 64)
    obs = menv.reset()
    flow, depth, seg, K, cam_to_world, _ = _expert_lookahead(menv, obs)
    sys1 = HandcraftedSystem1(HandcraftedConfig(track="object"))
    sys1.plan(flow, depth, seg, K, cam_to_world, obs)
    assert sys1.mode == "push" and sys1.phase == "approach"  # the button stays still while the expert approaches
    dist = [np.linalg.norm(o[:3] - o[4:7]) for o in _act(menv, sys1, obs, 10)]
    assert np.all(np.diff(dist) < 0) and dist[-1] < dist[0] - 0.05


def test_controller_tracking_follows_the_experts_hand():
    menv = mw.make_env("push-v3", "corner", 0, 64)
    obs = menv.reset()
    flow, depth, seg, K, cam_to_world, future = _expert_lookahead(menv, obs)
    sys1 = HandcraftedSystem1(HandcraftedConfig(track="controller"))
    sys1.plan(flow, depth, seg, K, cam_to_world, obs)
    assert sys1.mode == "follow" and np.linalg.norm(sys1.subgoals[0] - future[:3]) < 0.01
    dist = [np.linalg.norm(o[:3] - future[:3]) for o in _act(menv, sys1, obs, 10)]
    assert dist[-1] < 0.01 < dist[0]


def test_the_planned_object_motion_matches_the_pushed_puck():
    menv = mw.make_env("push-v3", "corner", 0, 128)
    obs, policy = menv.reset(), mw.expert("push-v3")
    for _ in range(35):  # until the expert's hand is at the puck and about to push it
        obs = menv.step(policy.get_action(obs))[0]
    flow, depth, seg, K, cam_to_world, future = _expert_lookahead(menv, obs)
    sys1 = HandcraftedSystem1(HandcraftedConfig(track="object"))
    sys1.plan(flow, depth, seg, K, cam_to_world, obs)
    planned = sys1.path[-1] - sys1.path[-2]
    assert np.linalg.norm(future[4:7] - obs[4:7]) > 0.01 and np.linalg.norm(planned - (future[4:7] - obs[4:7])) < 0.005
