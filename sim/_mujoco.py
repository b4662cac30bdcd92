"""MuJoCo backend, built from the robot's URDF through `mujoco.MjSpec`."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from robots import Robot, Side

from ._backend import MASSLESS_LINK_MASS, Backend
from ._errors import SimError
from ._pybullet import GRAVITY
from ._types import BackendKind, FootContact
from ._urdf import links_without_inertial

_log = logging.getLogger(__name__)

#: Robot geoms collide with the floor only (like PyBullet's default: no self-collision).
_ROBOT_CONTYPE, _ROBOT_CONAFFINITY = 2, 1
_FLOOR_CONTYPE, _FLOOR_CONAFFINITY = 1, 2


def _resolve_mesh(uri: str, robot: Robot) -> str:
    if uri.startswith("package://"):
        rel = uri[len("package://"):]
        for d in robot.package_dirs:
            if (d / rel).is_file():
                return str(d / rel)
        raise SimError(f"mesh {uri} does not resolve in {robot.package_dirs}")
    path = Path(uri.removeprefix("file://"))
    return str(path if path.is_absolute() else robot.urdf_path.parent / path)


class MuJoCoBackend(Backend):
    """`Backend` on MuJoCo.

    The model is the URDF through ``MjSpec.from_file`` with: ``package://`` mesh paths
    resolved, static links kept as bodies (so every URDF link has its body), links without
    ``<inertial>`` given `MASSLESS_LINK_MASS` like in PyBullet, a free joint on the root,
    one torque motor per actuated joint with ``ctrlrange`` = ±effort, an infinite floor
    plane, no self-collision, and the time step ``dt``. Friction: MuJoCo uses the larger
    of the two geoms' coefficients, so `set_friction` sets every geom (robot and floor)
    to mu. The free joint's linear velocity is world-frame: `state` rotates it into the
    root frame for Pinocchio.
    """

    kind = BackendKind.MUJOCO

    def __init__(self, robot: Robot, *, dt: float = 1e-3, gui: bool = False) -> None:
        super().__init__(robot, dt=dt)
        import mujoco

        self._mj = mujoco
        self._viewer = None
        try:
            spec = self._build_spec(robot)
            self.model = spec.compile()
        except ValueError as e:  # mujoco raises ValueError on compile errors
            raise SimError(f"MuJoCo could not build {robot.urdf_path.name}: {e}") from e
        self.data = mujoco.MjData(self.model)
        m = self.model
        names = [m.joint(j).name for j in range(m.njnt)]
        if m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or names[1:] != list(robot.joint_names):
            raise SimError(f"MuJoCo's joints of {robot.urdf_path.name} differ from Pinocchio's")
        self._body_ids = {m.body(b).name: b for b in range(m.nbody)}
        self._floor = self._floor_geom
        self._geom_body = np.array(m.geom_bodyid)
        foot_bodies = self._foot_link_names()
        self._feet = {side: frozenset(self._body_ids[n] for n in links if n in self._body_ids)
                      for side, links in foot_bodies.items()}
        self._foot_body_side = {b: side for side, bs in self._feet.items() for b in bs}
        self._force6 = np.zeros(6)
        self._xfrc_dirty = False
        self._badqacc = int(mujoco.mjtWarning.mjWARN_BADQACC)
        self._warn0 = 0
        if gui:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        self.set_friction(1.0)
        self.reset(robot.q_standing)

    def _build_spec(self, robot: Robot):
        mj = self._mj
        spec = mj.MjSpec.from_file(str(robot.urdf_path))
        spec.compiler.fusestatic = False
        spec.compiler.discardvisual = True
        for mesh in spec.meshes:
            mesh.file = _resolve_mesh(mesh.file, robot)
        massless = links_without_inertial(robot.urdf_path)
        for body in spec.bodies:
            if body.name in massless:
                body.explicitinertial = True
                body.mass = MASSLESS_LINK_MASS
                body.inertia = [1e-9] * 3
                body.ipos = [0, 0, 0]
                body.iquat = [1, 0, 0, 0]
        for geom in spec.geoms:
            geom.contype, geom.conaffinity = _ROBOT_CONTYPE, _ROBOT_CONAFFINITY
        root = spec.worldbody.first_body()
        root.add_freejoint(name="root_free")
        for name, effort in zip(robot.joint_names, robot.effort_limit, strict=True):
            act = spec.add_actuator(name=f"{name}_motor", target=name)
            act.trntype = mj.mjtTrn.mjTRN_JOINT
            act.set_to_motor()
            act.ctrllimited = True
            act.ctrlrange = [-float(effort), float(effort)]
        floor = spec.worldbody.add_geom(name="rw_floor", type=mj.mjtGeom.mjGEOM_PLANE,
                                        size=[0, 0, 1])
        floor.contype, floor.conaffinity = _FLOOR_CONTYPE, _FLOOR_CONAFFINITY
        spec.option.timestep = self.dt
        spec.option.gravity = [0, 0, -GRAVITY]
        return spec

    @property
    def _floor_geom(self) -> int:
        return self.model.geom("rw_floor").id

    def _foot_link_names(self) -> dict[Side, set[str]]:
        import pinocchio as pin

        model = self.robot.model
        return {
            foot.side: {f.name for f in model.frames
                        if f.type == pin.FrameType.BODY and f.parentJoint == foot.joint_id}
            for foot in self.robot.feet
        }

    # -------------------------------------------------------------- Backend API
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        q = d.qpos.copy()
        v = d.qvel.copy()
        w, x, y, z = q[3:7]
        q[3:7] = (x, y, z, w)
        rot = d.xmat[1].reshape(3, 3)  # body 1 = root (the free joint's body)
        v[:3] = rot.T @ d.qvel[:3]
        return q, v

    def contact_wrenches(self) -> dict[Side, FootContact]:
        mj, m, d = self._mj, self.model, self.data
        pts: dict[Side, list] = {Side.LEFT: [], Side.RIGHT: []}
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = con.geom1, con.geom2
            if con.exclude != 0 or (g1 != self._floor and g2 != self._floor):
                continue
            other = g2 if g1 == self._floor else g1
            side = self._foot_body_side.get(self._geom_body[other])
            if side is None:
                continue
            mj.mj_contactForce(m, d, i, self._force6)
            # Contact-frame force of geom1 on geom2, rows of con.frame = normal, t1, t2.
            force = con.frame.reshape(3, 3).T @ self._force6[:3]
            if other == g1:
                force = -force
            pts[side].append((con.pos.copy(), force))
        out = {}
        for side, lst in pts.items():
            if lst:
                out[side] = FootContact.from_points(np.array([x[0] for x in lst]),
                                                    np.array([x[1] for x in lst]))
            else:
                out[side] = FootContact.from_points(np.empty((0, 3)), np.empty((0, 3)))
        return out

    def non_foot_contact(self) -> bool:
        d = self.data
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = con.geom1, con.geom2
            if con.exclude != 0 or (g1 != self._floor and g2 != self._floor):
                continue
            other = g2 if g1 == self._floor else g1
            if self._geom_body[other] not in self._foot_body_side:
                return True
        return False

    def total_mass(self) -> float:
        return float(self.model.body_mass.sum())

    def unstable(self) -> bool:
        return int(self.data.warning[self._badqacc].number) > self._warn0

    # ---------------------------------------------------------------- internals
    def _reset(self, q: np.ndarray, v: np.ndarray) -> None:
        mj, d = self._mj, self.data
        mj.mj_resetData(self.model, d)
        d.qpos[:3] = q[:3]
        d.qpos[3:7] = (q[6], q[3], q[4], q[5])
        d.qpos[7:] = q[7:]
        mj.mj_kinematics(self.model, d)
        rot = d.xmat[1].reshape(3, 3)
        d.qvel[:3] = rot @ v[:3]
        d.qvel[3:] = v[3:]
        mj.mj_forward(self.model, d)
        self._warn0 = int(d.warning[self._badqacc].number)

    def _step(self, tau: np.ndarray) -> None:
        d = self.data
        d.ctrl[:] = tau
        self._mj.mj_step(self.model, d)
        if self._xfrc_dirty:
            d.xfrc_applied[:] = 0.0
            self._xfrc_dirty = False
        if self._viewer is not None and self._viewer.is_running():
            self._viewer.sync()

    def _set_friction(self, mu: float) -> None:
        # MuJoCo combines two geoms' friction with max(): set both sides to mu.
        self.model.geom_friction[:, 0] = mu

    def _link_handle(self, link: str, frame_id: int) -> object:
        if link not in self._body_ids:
            raise SimError(f"link {link!r} not in MuJoCo's model of {self.robot.name}")
        return self._body_ids[link]

    def _apply_force(self, handle: object, force: np.ndarray, point: np.ndarray) -> None:
        d = self.data
        body = int(handle)
        # xfrc_applied acts at the body's CoM: add the moment of the force about it.
        d.xfrc_applied[body, :3] += force
        d.xfrc_applied[body, 3:] += np.cross(point - d.xipos[body], force)
        self._xfrc_dirty = True

    def _close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
