"""The manipulation environment: a compiled scene, a tracking controller, cameras.

Action (7-D, each in [-1, 1]):
    ``a[0:3]``  EEF translation, world frame, scaled by ``POS_SCALE`` metres per step;
    ``a[3:6]``  EEF rotation as a world-frame axis-angle vector, scaled by ``ROT_SCALE``
                radians per step;
    ``a[6]``    gripper: -1 fully open (0.11 m), +1 fully closed; linear in between.
The target pose of a step is the current TCP pose plus the scaled delta (the robosuite
OSC-delta convention). The tracking controller turns it into joint targets by one
damped-least-squares IK step on the TCP Jacobian; joint position servos with gravity
compensation track them over the ``substeps`` physics steps of one control step.

Proprioception: TCP position (3), TCP orientation quaternion wxyz (4), gripper opening
(1, metres), arm joint positions (6).
"""
from __future__ import annotations

import mujoco
import numpy as np

from . import robot
from .render import SharedContextRenderer
from .scene import AGENT_CAMERA, WRIST_CAMERA, Scene, build_model

POS_SCALE = 0.02         # m per unit action per control step
ROT_SCALE = 0.15         # rad per unit action per control step
IK_DAMPING = 0.02        # damped least squares lambda
IK_ITERS = 3             # DLS iterations per control step
SETTLE_SECONDS = 0.3     # physics run at reset so objects come to rest


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=float))
    return m.reshape(3, 3)


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(m, dtype=float).reshape(9))
    return q


def _axis_angle_mat(w: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3)
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(w, dtype=float) / angle, angle)
    return quat_to_mat(q)


def rotation_error(r_target: np.ndarray, r_current: np.ndarray) -> np.ndarray:
    """World-frame axis-angle vector w with exp(w) @ r_current = r_target."""
    q = mat_to_quat(r_target @ r_current.T)
    if q[0] < 0:
        q = -q
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


class ManipulationEnv:
    """One scene, stepped at ``control_hz`` with both cameras rendered.

    Parameters
    ----------
    scene: the concrete scene (layout and appearance).
    image_size: square camera resolution in pixels.
    control_hz: control frequency; ``substeps = round(1 / (control_hz * physics_dt))``.
    physics_dt: MuJoCo timestep in seconds.
    render: if False, observations carry no images (fast path for planning and tests).
    """

    def __init__(self, scene: Scene, image_size: int = 64, control_hz: float = 20.0,
                 physics_dt: float = 0.002, render: bool = True):
        self.scene = scene
        self.image_size = int(image_size)
        self.model = build_model(scene, self.image_size, physics_dt)
        self.data = mujoco.MjData(self.model)
        self.substeps = max(1, int(round(1.0 / (control_hz * physics_dt))))
        self.control_dt = self.substeps * physics_dt
        self.render_enabled = render
        m = self.model
        self._arm_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in robot.JOINT_NAMES])
        self._arm_dof = np.array([m.jnt_dofadr[m.joint(n).id] for n in robot.JOINT_NAMES])
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in robot.FINGER_JOINTS])
        self._arm_act = np.array([m.actuator(f"act_{n}").id for n in robot.JOINT_NAMES])
        self._finger_act = np.array([m.actuator(f"act_{n}").id for n in robot.FINGER_JOINTS])
        self._tcp = m.site(robot.TCP_SITE).id
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._damp = (IK_DAMPING ** 2) * np.eye(6)   # the DLS damping term, built once
        self._scratch = mujoco.MjData(m)     # kinematics-only copy for the IK iterations
        self._qpos0 = m.qpos0.copy()         # initial qpos: objects at the scene's layout
        self._renderer = None
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self.t = 0

    # ------------------------------------------------------------------ state
    def same_structure(self, scene: Scene) -> bool:
        """Whether ``scene`` differs from the current one only in poses (no rebuild)."""
        a, b = self.scene, scene
        return (a.environment == b.environment
                and [(f.name, f.type, f.color) for f in a.fixtures] == [(f.name, f.type, f.color) for f in b.fixtures]
                and [(o.name, o.type, o.look) for o in a.objects] == [(o.name, o.type, o.look) for o in b.objects])

    def set_scene(self, scene: Scene) -> None:
        """Move fixtures and objects to ``scene``'s poses (same structure); call :meth:`reset` next."""
        if not self.same_structure(scene):
            raise ValueError("set_scene needs a scene with the same fixtures, objects and looks; "
                             "build a new ManipulationEnv instead")
        # compile the new scene and copy its fixture poses, so the values are bit-identical
        # to those of a freshly built env (the renderer's GL context is kept)
        fresh = build_model(scene, self.image_size, self.model.opt.timestep)
        for f in scene.fixtures:
            a, b = self.model.body(f.name).id, fresh.body(f.name).id
            self.model.body_pos[a] = fresh.body_pos[b]
            self.model.body_quat[a] = fresh.body_quat[b]
        self._qpos0 = fresh.qpos0.copy()
        self.scene = scene

    def reset(self) -> dict:
        """Arm at home, gripper open, objects at the scene's layout, settled."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self._qpos0
        self.data.qpos[self._arm_qpos] = robot.HOME_QPOS
        self.data.qpos[self._finger_qpos] = robot.FINGER_MAX
        self.data.ctrl[self._arm_act] = robot.HOME_QPOS
        self.data.ctrl[self._finger_act] = robot.FINGER_MAX
        mujoco.mj_forward(self.model, self.data)
        n = int(round(SETTLE_SECONDS / self.model.opt.timestep))
        mujoco.mj_step(self.model, self.data, nstep=n)
        self.data.time = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.t = 0
        return self.observe()

    def get_state(self) -> np.ndarray:
        """Full integration state (time, qpos, qvel, act, warm start, ctrl...)."""
        size = mujoco.mj_stateSize(self.model, self._state_spec)
        out = np.zeros(size)
        mujoco.mj_getState(self.model, self.data, out, self._state_spec)
        return out

    def set_state(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, np.asarray(state, dtype=float), self._state_spec)
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ kinematics
    def tcp_pos(self) -> np.ndarray:
        return self.data.site_xpos[self._tcp].copy()

    def tcp_mat(self) -> np.ndarray:
        return self.data.site_xmat[self._tcp].reshape(3, 3).copy()

    def gripper_opening(self) -> float:
        return float(self.data.qpos[self._finger_qpos].sum())

    def body_pos(self, name: str) -> np.ndarray:
        return self.data.body(name).xpos.copy()

    def body_mat(self, name: str) -> np.ndarray:
        return self.data.body(name).xmat.reshape(3, 3).copy()

    def joint_value(self, name: str) -> float:
        return float(self.data.qpos[self.model.jnt_qposadr[self.model.joint(name).id]])

    # ------------------------------------------------------------------ control
    def ik_targets(self, dpos: np.ndarray, drot: np.ndarray) -> np.ndarray:
        """Joint targets placing the TCP at its current pose moved by (dpos, drot).

        Damped least squares on the TCP Jacobian, iterated ``IK_ITERS`` times on a
        kinematics-only scratch copy so the linearisation error vanishes.
        """
        m, sd = self.model, self._scratch
        p_goal = self.tcp_pos() + dpos
        r_goal = _axis_angle_mat(drot) @ self.tcp_mat()
        sd.qpos[:] = self.data.qpos
        q = sd.qpos[self._arm_qpos].copy()
        for _ in range(IK_ITERS):
            mujoco.mj_kinematics(m, sd)
            mujoco.mj_comPos(m, sd)
            err = np.concatenate([p_goal - sd.site_xpos[self._tcp],
                                  rotation_error(r_goal, sd.site_xmat[self._tcp].reshape(3, 3))])
            mujoco.mj_jacSite(m, sd, self._jacp, self._jacr, self._tcp)
            jac = np.vstack([self._jacp[:, self._arm_dof], self._jacr[:, self._arm_dof]])
            jjt = jac @ jac.T + self._damp
            q = q + jac.T @ np.linalg.solve(jjt, err)
            sd.qpos[self._arm_qpos] = q
        return q

    def step(self, action: np.ndarray, observe: bool = True) -> dict | None:
        """Apply one 7-D action for one control step and return the observation (None with
        ``observe=False``: a caller that reads no observation this step skips assembling it)."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        if a.shape != (7,):
            raise ValueError(f"action must have shape (7,), got {a.shape}")
        q_des = self.ik_targets(a[:3] * POS_SCALE, a[3:6] * ROT_SCALE)
        self.data.ctrl[self._arm_act] = q_des
        self.data.ctrl[self._finger_act] = robot.FINGER_MAX * (1.0 - a[6]) / 2.0
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)
        # mj_step leaves position-derived quantities one substep stale; recompute them so
        # observations, predicates and a later set_state() all agree exactly
        mujoco.mj_forward(self.model, self.data)
        self.t += 1
        return self.observe() if observe else None

    # ------------------------------------------------------------------ observation
    def proprio(self) -> dict:
        return {
            "ee_pos": self.tcp_pos().astype(np.float32),
            "ee_quat": mat_to_quat(self.tcp_mat()).astype(np.float32),
            "gripper_qpos": np.array([self.gripper_opening()], dtype=np.float32),
            "joint_pos": self.data.qpos[self._arm_qpos].astype(np.float32),
        }

    def render(self, camera: str) -> np.ndarray:
        if self._renderer is None:
            self._renderer = SharedContextRenderer(self.model, self.image_size, self.image_size)
        self._renderer.update_scene(self.data, camera)
        return self._renderer.render()

    def observe(self) -> dict:
        obs = self.proprio()
        if self.render_enabled:
            obs["agentview_rgb"] = self.render(AGENT_CAMERA)
            obs["eye_in_hand_rgb"] = self.render(WRIST_CAMERA)
        return obs

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass
