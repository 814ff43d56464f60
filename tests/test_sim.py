"""The simulator: model structure, grasping by friction, controller, state round trips."""
import numpy as np
import pytest

from ectlab.data import expert
from ectlab.sim import assets
from ectlab.sim.env import POS_SCALE, ManipulationEnv
from ectlab.sim.scene import PlacedFixture, PlacedObject, Scene
from ectlab.tasks.predicates import touching_fingers


def _scene(**kw):
    return Scene(fixtures=(PlacedFixture("plate", "plate", (0.05, 0.18)),
                           PlacedFixture("basket", "basket", (0.10, -0.20))),
                 objects=(PlacedObject("cube", "cube", (-0.12, 0.0)),
                          PlacedObject("can", "can", (-0.05, 0.20))), **kw)


def test_no_welds_no_mocap_and_fixed_base():
    env = ManipulationEnv(_scene(), render=False)
    assert env.model.neq == 0, "no equality constraints (welds) allowed"
    assert env.model.nmocap == 0, "no mocap bodies allowed"
    base = env.model.body("robot_base")
    assert env.model.body_jntnum[base.id] == 0   # the base is not jointed
    # six arm hinges, two finger slides, one free joint per object
    types = list(env.model.jnt_type)
    assert types.count(0) == 2 and types.count(3) == 6 and types.count(2) == 2


def test_action_moves_tcp_by_documented_scale():
    env = ManipulationEnv(_scene(), render=False)
    env.reset()
    p0 = env.tcp_pos()
    for _ in range(5):
        env.step(np.array([0.5, 0, 0, 0, 0, 0, -1.0]))
    moved = env.tcp_pos() - p0
    commanded = 5 * 0.5 * POS_SCALE
    assert moved[0] == pytest.approx(commanded, rel=0.1)
    # servo tracking is not perfect: cross-axis error stays within a fifth of the motion
    assert np.linalg.norm(moved[1:]) < 0.2 * commanded
    with pytest.raises(ValueError):
        env.step(np.zeros(6))


def test_object_is_lifted_by_friction_only():
    env = ManipulationEnv(_scene(), render=False)
    env.reset()
    rng = np.random.default_rng(0)
    f = expert.PathFollower(expert.plan_pick(env, "cube", rng, 0.0))
    while not f.done:
        env.step(f.action(env))
        f.advance(env)
    assert env.body_pos("cube")[2] > 0.15            # carried well above the table
    assert touching_fingers(env, "cube")             # held by finger contact
    # open the gripper: the cube falls
    for _ in range(15):
        env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
    for _ in range(10):
        env.step(np.zeros(7))
    assert env.body_pos("cube")[2] < 0.02


def test_state_roundtrip_reproduces_render():
    env = ManipulationEnv(_scene(), image_size=32, render=True)
    env.reset()
    for _ in range(3):
        env.step(np.array([0.3, 0.2, -0.2, 0, 0, 0.1, 0.5]))
    s = env.get_state()
    obs = env.observe()
    env.step(np.array([1.0, 0, 0, 0, 0, 0, -1]))
    env.set_state(s)
    again = env.observe()
    for k in ("agentview_rgb", "eye_in_hand_rgb", "ee_pos", "joint_pos"):
        np.testing.assert_array_equal(obs[k], again[k])
    assert obs["agentview_rgb"].dtype == np.uint8 and obs["agentview_rgb"].shape == (32, 32, 3)


def test_appearance_changes_look_not_type():
    look = assets.Appearance(color="blue", scale=1.1, texture="checker")
    scene = Scene(fixtures=(), objects=(PlacedObject("cube", "cube", (0.0, 0.0), appearance=look),))
    env = ManipulationEnv(scene, render=False)
    assert env.scene.object("cube").type == "cube"
    g = env.model.geom("cube_g0")
    assert env.model.geom_size[g.id][0] == pytest.approx(0.0225 * 1.1, rel=1e-4)
    with pytest.raises(ValueError):
        assets.Appearance(color="chartreuse").validate()


def test_drawer_opens_with_expert():
    scene = Scene(fixtures=(PlacedFixture("cabinet", "cabinet", (0.2, 0.0)),), objects=())
    env = ManipulationEnv(scene, render=False)
    env.reset()
    assert env.joint_value("cabinet_slide") < 0.01
    f = expert.PathFollower(expert.plan_open_drawer(env, "cabinet", np.random.default_rng(0), 0.0))
    while not f.done:
        env.step(f.action(env))
        f.advance(env)
    assert env.joint_value("cabinet_slide") > 0.12


def test_step_without_observation_is_the_same_step():
    """step(a, observe=False) (what the rollout runner does between chunk starts) leaves the
    simulator in exactly the state step(a) does, and returns nothing."""
    a_env, b_env = ManipulationEnv(_scene(), render=False), ManipulationEnv(_scene(), render=False)
    a_env.reset(), b_env.reset()
    rng = np.random.default_rng(0)
    for _ in range(6):
        act = rng.uniform(-1, 1, size=7)
        assert isinstance(a_env.step(act), dict)
        assert b_env.step(act, observe=False) is None
    assert np.array_equal(a_env.get_state(), b_env.get_state())
    assert all(np.array_equal(v, b_env.observe()[k]) for k, v in a_env.observe().items())


def test_shared_context_renderer_draws_what_mujoco_renderer_draws():
    """Several models' renderers alive in the one shared GL context, interleaved, each
    frame byte-identical to ``mujoco.Renderer``'s; closing one leaves the others drawing."""
    import mujoco

    from ectlab.sim.render import SharedContextRenderer
    from ectlab.sim.scene import AGENT_CAMERA, WRIST_CAMERA
    look = assets.Appearance(color="blue", scale=1.1, texture="checker")
    scenes = [_scene(), Scene(fixtures=(), objects=(PlacedObject("cube", "cube", (0.0, 0.05), appearance=look),)),
              _scene()]
    envs = [ManipulationEnv(s, image_size=32, render=False) for s in scenes]
    ref = [mujoco.Renderer(e.model, 32, 32) for e in envs]
    new = [SharedContextRenderer(e.model, 32, 32) for e in envs]
    frames = []
    for step in range(2):
        for e, a, b in zip(envs, ref, new):
            if step == 0:
                e.reset()
            for cam in (AGENT_CAMERA, WRIST_CAMERA):
                a.update_scene(e.data, camera=cam)
                b.update_scene(e.data, cam)
                want, got = a.render(), b.render()
                assert got.dtype == np.uint8 and got.shape == (32, 32, 3)
                np.testing.assert_array_equal(got, want)
                frames.append(got)
            e.step(np.array([0.5, -0.3, -0.2, 0, 0, 0.1, 0.5]))
    assert not np.array_equal(frames[0], frames[2])      # the scenes differ, so do the frames
    new[0].close()
    new[1].update_scene(envs[1].data, AGENT_CAMERA)
    ref[1].update_scene(envs[1].data, camera=AGENT_CAMERA)
    np.testing.assert_array_equal(new[1].render(), ref[1].render())
    with pytest.raises(RuntimeError, match="after close"):
        new[0].render()
    with pytest.raises(ValueError, match="does not exist"):
        new[1].update_scene(envs[1].data, "no_such_camera")
    for r in ref + new:
        r.close()
