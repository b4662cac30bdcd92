"""MuJoCo backend, built from the robot's URDF through `mujoco.MjSpec`."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from robots import GRAVITY, Robot, Side

from ._backend import Backend
from ._errors import SimError
from ._types import BackendKind, FootContact
from ._urdf import MASSLESS_LINK_MASS, links_without_inertial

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
        if m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or sorted(names[1:]) != sorted(
            robot.joint_names
        ):
            raise SimError(f"MuJoCo's joints of {robot.urdf_path.name} differ from Pinocchio's")
        # MuJoCo may order the URDF tree differently (Talos): index joints by name.
        jid = {n: j for j, n in enumerate(names)}
        self._qadr = np.array([m.jnt_qposadr[jid[n]] for n in robot.joint_names])
        self._dadr = np.array([m.jnt_dofadr[jid[n]] for n in robot.joint_names])
        self._body_ids = {m.body(b).name: b for b in range(m.nbody)}
        self._floor = self._floor_geom
        self._geom_body = np.array(m.geom_bodyid)
        foot_bodies = self._foot_link_names()
        self._feet = {side: frozenset(self._body_ids[n] for n in links if n in self._body_ids)
                      for side, links in foot_bodies.items()}
        self._foot_body_side = {b: side for side, bs in self._feet.items() for b in bs}
        # Class of each geom's body: 0 left foot, 1 right foot, 2 another robot link.
        self._geom_class = np.full(m.ngeom, 2, dtype=int)
        for g in range(m.ngeom):
            side = self._foot_body_side.get(int(self._geom_body[g]))
            if side is not None:
                self._geom_class[g] = 0 if side is Side.LEFT else 1
        self._contacts = None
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

    # -------------------------------------------------------------- Backend API
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        q = np.empty(self.robot.nq)
        v = np.empty(self.robot.nv)
        q[:3] = d.qpos[:3]
        w, x, y, z = d.qpos[3:7]
        q[3:7] = (x, y, z, w)
        q[7:] = d.qpos[self._qadr]
        rot = d.xmat[1].reshape(3, 3)  # body 1 = root (the free joint's body)
        v[:3] = rot.T @ d.qvel[:3]
        v[3:6] = d.qvel[3:6]
        v[6:] = d.qvel[self._dadr]
        return q, v

    def _floor_contacts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices, robot geom and its class (0 left, 1 right, 2 other link) of the
        active floor contacts of the last step (computed once per step)."""
        if self._contacts is None:
            con = self.data.contact
            if self.data.ncon == 0:
                empty = np.empty(0, dtype=int)
                self._contacts = (empty, empty, empty)
            else:
                g1, g2 = con.geom1, con.geom2
                on_floor = ((g1 == self._floor) | (g2 == self._floor)) & (con.exclude == 0)
                idx = np.flatnonzero(on_floor)
                other = np.where(g1[idx] == self._floor, g2[idx], g1[idx])
                self._contacts = (idx, other, self._geom_class[other])
        return self._contacts

    def contact_wrenches(self) -> dict[Side, FootContact]:
        mj, m, d = self._mj, self.model, self.data
        idx, _, cls = self._floor_contacts()
        feet = cls < 2
        out = {Side.LEFT: FootContact.from_points(np.empty((0, 3)), np.empty((0, 3)))}
        out[Side.RIGHT] = out[Side.LEFT]
        if not feet.any():
            return out
        sel = idx[feet]
        con = d.contact
        frames = con.frame[sel].reshape(-1, 3, 3)
        points = con.pos[sel]
        # Contact-frame force of geom1 on geom2; rows of frame = normal, t1, t2.
        local = np.empty((sel.size, 3))
        for r, i in enumerate(sel):
            mj.mj_contactForce(m, d, int(i), self._force6)
            local[r] = self._force6[:3]
        forces = np.einsum("kij,ki->kj", frames, local)
        forces[con.geom2[sel] == self._floor] *= -1.0
        sides = cls[feet]
        for j, side in enumerate((Side.LEFT, Side.RIGHT)):
            mask = sides == j
            if mask.any():
                out[side] = FootContact.from_points(points[mask], forces[mask])
        return out

    def non_foot_contact(self) -> bool:
        return bool(np.any(self._floor_contacts()[2] == 2))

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
        d.qpos[self._qadr] = q[7:]
        mj.mj_kinematics(self.model, d)
        rot = d.xmat[1].reshape(3, 3)
        d.qvel[:3] = rot @ v[:3]
        d.qvel[3:6] = v[3:6]
        d.qvel[self._dadr] = v[6:]
        mj.mj_forward(self.model, d)
        self._contacts = None
        self._warn0 = int(d.warning[self._badqacc].number)

    def _step(self, tau: np.ndarray) -> None:
        d = self.data
        d.ctrl[:] = tau
        self._mj.mj_step(self.model, d)
        self._contacts = None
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
