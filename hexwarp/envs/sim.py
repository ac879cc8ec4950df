"""The simulated world: Newton model of N hexapods, the 1 kHz controller loop, and its graph.

One policy step is `substeps` × (gait blend → CPG → foot mapping → IK → PD → MuJoCo step), then one contact
sensor update. That loop is Warp launches only, so it is recorded once and replayed as a
graph (CUDA graph on GPU, Warp's APIC replay on CPU). The state is stepped in place
(SolverMuJoCo accepts state_in is state_out), so torch views of it never go stale.
"""

from __future__ import annotations

import gc
import warnings
from collections.abc import Callable

import newton
import numpy as np
import torch
import warp as wp
from newton._src.solvers.mujoco.constants import SOLREF_MODE_RAW
from newton.sensors import SensorContact

from hexwarp.envs.actions import ActionTerm, make_action_term
from hexwarp.envs.config import ContactCfg, EnvCfg
from hexwarp.envs.views import TorchViews
from hexwarp.envs.gait_sizes import check_stride, resolve_gait
from hexwarp.kernels import (cpg_reset, cpg_step, foot_mapping, gait_blend, gait_settle, inverse_kinematics, pd_torque,
                             phase_table)
from hexwarp.kernels.contacts import accumulate_overflow
from hexwarp.kernels.cpg import CPGParams
from hexwarp.kernels.energy import accumulate_joint_work, mechanical_energy
from hexwarp.kernels.ik import LegGeometry
from hexwarp.kernels.terrain_contacts import (MJ_CAPSULE, MJ_HFIELD, MJ_SPHERE, DirectHfieldContacts,
                                              surface_hfield_contacts)
from hexwarp.robot.builder import add_hexapod
from hexwarp.robot.layout import NUM_JOINTS, NUM_LEGS
from hexwarp.robot.model import RobotSpec
from hexwarp.robot.spec import spec_for
from hexwarp.terrain import TerrainMap, add_terrain_to_builder, generate_terrain

COORDS_PER_WORLD = 7 + NUM_JOINTS
DOFS_PER_WORLD = 6 + NUM_JOINTS
BODIES_PER_WORLD = 1 + NUM_JOINTS
FOOT_BODIES = [3 + 3 * leg for leg in range(NUM_LEGS)]  # tibia links, per world
COLLISION_BODIES = [0] + [b for leg in range(NUM_LEGS) for b in (1 + 3 * leg, 2 + 3 * leg)]  # base, coxa, femur


def share_cuda_stream(device: wp.Device) -> None:
    """Make torch and Warp issue their work on one stream, so it stays ordered without host syncs.

    The stream is created by torch (non-blocking): torch's default legacy stream cannot be captured
    ("unknown stream", seen on an H100), and torch >= 2.12 refuses to capture on a blocking stream,
    which is what Warp creates. Warp adopts the torch stream as the device's current stream.
    """
    wp.set_device(device)
    torch.cuda.synchronize(device.alias)
    shared = _SHARED_STREAMS.get(device.alias)
    if shared is not None and torch.cuda.current_stream(device.alias) == shared:
        return  # a second env on this device keeps the stream the first one set up
    stream = torch.cuda.Stream(device=device.alias)
    wp.set_stream(wp.stream_from_torch(stream), device=device)
    torch.cuda.set_stream(stream)
    _SHARED_STREAMS[device.alias] = stream


_SHARED_STREAMS: dict[str, torch.cuda.Stream] = {}


def nominal_base_height(cfg: EnvCfg, spec: RobotSpec) -> float:
    """Base height over flat ground with the feet at the nominal stance, plus the spawn clearance."""
    return cfg.robot.stance_height - float(spec.hip_positions[:, 2].mean()) + spec.foot_radius + \
        cfg.robot.spawn_clearance


def build_world_model(cfg: EnvCfg, spec: RobotSpec, terrain: TerrainMap | None, num_worlds: int,
                      device) -> newton.Model:
    """N separate worlds of the hexapod on a ground plane or the terrain heightfield.

    A free function so that other users (the video renderer's CPU copy) build exactly the same scene.
    With `sim.backend = "mujoco_c"` the N robots are N articulations of ONE world (MuJoCo C simulates a
    single world), laid out one after another (the same 25 coords / 24 dofs / 19 bodies per robot the
    views assume) and each in its own collision group, so robots that spawn close together on a shared
    terrain block pass through each other as they do in separate worlds.
    """
    robot = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(robot)
    robot.rigid_gap = cfg.sim.rigid_gap
    robot.default_shape_cfg.mu = cfg.sim.friction
    add_hexapod(robot, spec, wp.transform((0.0, 0.0, nominal_base_height(cfg, spec)), wp.quat_identity()),
                armature=cfg.robot.armature)
    if cfg.sim.contact.foot_link_shapes == "foot":
        drop_shank_collisions(robot)
    mode = heightfield_contact_mode(cfg)
    if mode == "direct":
        leave_round_shapes_to_hexwarp(robot)
    if mode != "prism":
        warn_of_prism_feet(robot, mode)
    world = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(world)
    world.rigid_gap = cfg.sim.rigid_gap
    world.default_shape_cfg.mu = cfg.sim.friction
    one_world = cfg.sim.backend == "mujoco_c"
    world.replicate(robot, num_worlds, separate_worlds=not one_world)
    if one_world:
        shapes_per_robot = len(robot.shape_body)
        world.shape_collision_group[:] = [1 + i // shapes_per_robot for i in range(len(world.shape_collision_group))]
    if terrain is None:
        world.add_ground_plane()
    else:
        add_terrain_to_builder(world, terrain, cfg.terrain)
    if one_world:  # the ground collides with every robot group
        world.shape_collision_group[num_worlds * shapes_per_robot:] = \
            [-1] * (len(world.shape_collision_group) - num_worlds * shapes_per_robot)
    model = world.finalize(device=device)
    model.set_gravity(cfg.sim.gravity)  # the solvers read it when they are built
    apply_contact_cfg(model, cfg.sim.contact)
    if cfg.sim.joint_limit_solref is not None:
        apply_joint_limit_solref(model, cfg.sim.joint_limit_solref)
    return model


def drop_shank_collisions(robot: newton.ModelBuilder) -> None:
    """Take every shape of a foot link but its foot sphere out of collision (one robot's builder). A
    foot link without a sphere has a capsule foot, which is its collision itself: it stays."""
    sphere_links = {body for body, kind in zip(robot.shape_body, robot.shape_type, strict=True)
                    if body in FOOT_BODIES and kind == newton.GeoType.SPHERE}
    for shape, (body, kind) in enumerate(zip(robot.shape_body, robot.shape_type, strict=True)):
        if body in sphere_links and kind != newton.GeoType.SPHERE:
            robot.shape_flags[shape] &= ~int(newton.ShapeFlags.COLLIDE_SHAPES)


def heightfield_contact_mode(cfg: EnvCfg) -> str:
    """How the robot meets the terrain: sim.contact.heightfield_contacts where there is a heightfield and
    MuJoCo-Warp collides it, else "prism" (MuJoCo's own: a plane, or the MuJoCo C backend)."""
    if cfg.terrain is None or cfg.sim.backend == "mujoco_c":
        return "prism"
    return cfg.sim.contact.heightfield_contacts


ROUND_SHAPES = (newton.GeoType.SPHERE, newton.GeoType.CAPSULE)  # what surface and direct contacts measure


def prism_foot_shapes(robot: newton.ModelBuilder) -> list[str]:
    """The foot links' colliding shapes that are not spheres or capsules (one robot's builder), as
    "link type" (e.g. "RF_shank box"): surface and direct heightfield contacts measure round shapes only."""
    collide = int(newton.ShapeFlags.COLLIDE_SHAPES)
    return [f"{robot.body_label[body].rsplit('/', 1)[-1]} {newton.GeoType(kind).name.lower()}"
            for body, kind, flags in zip(robot.shape_body, robot.shape_type, robot.shape_flags, strict=True)
            if body in FOOT_BODIES and kind not in ROUND_SHAPES and flags & collide]


def warn_of_prism_feet(robot: newton.ModelBuilder, mode: str) -> None:
    """One line where a foot is not round: it gets MuJoCo's prism contacts, not ``mode``'s (warnings shows a
    message once, so rebuilding the robot does not repeat it)."""
    shapes = prism_foot_shapes(robot)
    if shapes:
        warnings.warn(f"sim.contact.heightfield_contacts = {mode!r} measures spheres and capsules only: foot "
                      f"geom{'s' if len(shapes) > 1 else ''} {', '.join(shapes)} get{'' if len(shapes) > 1 else 's'} "
                      "MuJoCo's prism contacts ('prism'; robots/README.md, Contacts)", UserWarning, stacklevel=2)


def leave_round_shapes_to_hexwarp(robot: newton.ModelBuilder) -> None:
    """Collision group 0 for the robot's spheres and capsules (one robot's builder): MuJoCo's masks then
    collide them with nothing, and hexwarp.kernels.terrain_contacts.DirectHfieldContacts finds their
    terrain contacts. Separate worlds and no self-collision: the terrain is all they touch."""
    for shape, kind in enumerate(robot.shape_type):
        if kind in ROUND_SHAPES:
            robot.shape_collision_group[shape] = 0


def apply_contact_cfg(model: newton.Model, contact: ContactCfg) -> None:
    """Give every shape the same raw MuJoCo solref/solimp (so contacts mix to exactly these) and the
    heightfield its base thickness; read when SolverMuJoCo converts the model."""
    n = model.shape_count
    model.mujoco.solref.assign(np.tile(np.asarray(contact.solref, np.float32), (n, 1)))
    model.mujoco.solref_mode.assign(np.full(n, SOLREF_MODE_RAW, np.int32))
    model.mujoco.geom_solimp.assign(np.tile(np.asarray(contact.solimp, np.float32), (n, 1)))
    model.mujoco.hfield_base.assign(np.full(n, contact.hfield_base, np.float32))


def apply_joint_limit_solref(model: newton.Model, solref: tuple[float, float]) -> None:
    """Give every joint dof the same raw MuJoCo solreflimit (Newton would derive one from its limit gains)."""
    n = model.joint_dof_count
    model.mujoco.solreflimit.assign(np.tile(np.asarray(solref, np.float32), (n, 1)))
    model.mujoco.solreflimit_mode.assign(np.full(n, SOLREF_MODE_RAW, np.int32))


def direct_contacts_for(mj_model, device, crease_rows: bool) -> DirectHfieldContacts:
    """The direct heightfield contacts of a converted model: its one heightfield against the robot's spheres and
    capsules (the round geoms MuJoCo's masks leave out); ``crease_rows`` as ``ContactCfg.crease_rows``."""
    kinds = np.asarray(mj_model.geom_type)
    fields = np.flatnonzero(kinds == MJ_HFIELD)
    round_geoms = np.flatnonzero(np.isin(kinds, (MJ_SPHERE, MJ_CAPSULE)) & (np.asarray(mj_model.geom_bodyid) != 0))
    if len(fields) != 1:
        raise ValueError(f"sim.contact.heightfield_contacts = 'direct' needs one heightfield, the model has "
                         f"{len(fields)}: use 'surface'")
    return DirectHfieldContacts(round_geoms, int(fields[0]), device, crease_rows)


class HexapodSim:
    """Owns model, solver, state, control, sensors and the controller buffers."""

    def __init__(self, cfg: EnvCfg, device: str) -> None:
        self.spec: RobotSpec = spec_for(cfg.robot)
        # the robot's own stance and stride sizes where the config keeps the defaults, then checked against
        # its reach and joint limits before anything is built
        self.cfg = cfg = resolve_gait(cfg, self.spec)
        check_stride(self.spec, cfg)
        self.mujoco_c = cfg.sim.backend == "mujoco_c"
        if self.mujoco_c and str(device).startswith("cuda"):
            raise ValueError(f"sim.backend = 'mujoco_c' runs MuJoCo's C library on the CPU, got device {device!r}: "
                             "use device 'cpu' (or sim.backend=mujoco_warp on a GPU)")
        # A Newton model sits in a reference cycle (a deprecated-alias closure on model.mujoco holds the
        # model), so a dropped env's arrays wait for the cyclic collector; free them before building
        # another, or a loop over envs (evaluations, sweeps) holds several at once.
        gc.collect()
        self.device = wp.get_device(device)
        self.num_envs = n = cfg.num_envs
        # the action mode, chosen once: what the substep loop and the resets run for it
        self.action_term: ActionTerm = make_action_term(cfg.action, wp.device_to_torch(self.device))
        # MuJoCo C cannot be recorded: its step is host code, so a replayed graph would skip the physics
        self.use_graph = cfg.sim.use_cuda_graph and not self.mujoco_c
        # heightfield contacts measured from the surface, not MuJoCo's prisms (hexwarp.kernels.terrain_contacts)
        self.heightfield_contacts = heightfield_contact_mode(cfg)
        self.surface_contacts = self.heightfield_contacts in ("surface", "direct")
        self.terrain: TerrainMap | None = generate_terrain(cfg.terrain) if cfg.terrain is not None else None
        if self.device.is_cuda:
            share_cuda_stream(self.device)
        self.model = build_world_model(cfg, self.spec, self.terrain, n, self.device)
        # the contact and constraint budgets are per robot; MuJoCo C has one world holding all N robots
        per_world = n if self.mujoco_c else 1
        self.solver = newton.solvers.SolverMuJoCo(
            self.model, use_mujoco_contacts=True, use_mujoco_cpu=self.mujoco_c,
            njmax=cfg.sim.njmax * per_world, nconmax=cfg.sim.nconmax * per_world,
            iterations=cfg.sim.solver_iterations or None, ls_iterations=cfg.sim.ls_iterations or None,
            tolerance=cfg.sim.solver_tolerance or None, ls_tolerance=cfg.sim.ls_tolerance or None,
            cone=cfg.sim.cone)
        # MuJoCo-Warp's slot between its narrow phase and the constraints
        if self.heightfield_contacts == "surface":
            self.solver.mjw_model.callback.contactfilter = surface_hfield_contacts
        elif self.heightfield_contacts == "direct":
            self.solver.mjw_model.callback.contactfilter = direct_contacts_for(self.solver.mj_model, self.device,
                                                                                cfg.sim.contact.crease_rows)
        self.state = self.model.state()
        self.control = self.model.control()
        self.sensor = SensorContact(self.model, sensing_bodies="*", request_contact_attributes=False)
        pipe = newton.CollisionPipeline(self.model, rigid_contact_max=self.solver.get_max_contact_count())
        self.contacts = pipe.contacts()
        # MuJoCo C reports no overflow bitmask (Newton warns when its contacts exceed the export capacity)
        overflow = set() if self.mujoco_c else {self.solver.ObservableKind.OVERFLOW}
        self.observables = self.solver.observables(kinds=set(self.sensor.solver_observable_kinds) | overflow,
                                                   contacts=self.contacts)
        # the sensor reads contact forces once per policy step, so only the last substep exports them
        self.overflow_observables = self.solver.observables(kinds=overflow)
        self._alloc_controller(n)
        self._graph = None

    # ---------------------------------------------------------------- building
    @property
    def nominal_base_height(self) -> float:
        return nominal_base_height(self.cfg, self.spec)

    def _alloc_controller(self, n: int) -> None:
        d, f32 = self.device, wp.float32
        spec, rc = self.spec, self.cfg.robot
        self.cpg_params = CPGParams(alpha=self.cfg.cpg.alpha, beta=self.cfg.cpg.beta, mu=self.cfg.cpg.mu,
                                    omega=self.cfg.cpg.omega, coupling=self.cfg.cpg.coupling)
        # per robot, so that a gait change is a write into device arrays the captured step reads (set_gait)
        self.phases = phase_table(self.cfg.cpg.phases, n, d)
        self.phase_from = phase_table(self.cfg.cpg.phases, n, d)
        self.phase_to = phase_table(self.cfg.cpg.phases, n, d)
        self.gait_progress = wp.ones(n, dtype=f32, device=d)
        # the share of a gait change one physics step covers (1: the new table at once)
        t = self.cfg.cpg.gait_transition_s
        self.gait_rate = min(1.0, self.cfg.sim.dt / t) if t > 0 else 1.0
        self.nominal_feet = spec.nominal_feet(rc.stance_radius, rc.stance_height)
        self.nominal = wp.array(self.nominal_feet.astype(np.float32), dtype=wp.vec3, device=d)
        self.geometry = LegGeometry(tuple(spec.mount_yaw), tuple(spec.coxa_length), tuple(spec.femur_length),
                                    tuple(spec.tibia_length), tuple(spec.joint_sign.tolist()),
                                    tuple(spec.joint_offset.tolist())).to_warp(d)
        self.q_lower = wp.array(spec.q_lower.astype(np.float32), dtype=f32, device=d)
        self.q_upper = wp.array(spec.q_upper.astype(np.float32), dtype=f32, device=d)
        self.kp = wp.full(NUM_JOINTS, rc.kp, dtype=f32, device=d)
        self.kd = wp.full(NUM_JOINTS, rc.kd, dtype=f32, device=d)
        self.effort = wp.array(spec.effort_limit.astype(np.float32), dtype=f32, device=d)
        self.gain_scale = wp.ones((n, 3), dtype=f32, device=d)  # hexwarp.envs.randomization's gains term
        self.cpg_x = wp.zeros((n, NUM_LEGS), dtype=f32, device=d)
        self.cpg_y = wp.zeros((n, NUM_LEGS), dtype=f32, device=d)
        self.k1 = wp.zeros((n, NUM_LEGS), dtype=f32, device=d)
        self.d_step = wp.zeros(n, dtype=f32, device=d)
        self.phi = wp.zeros(n, dtype=f32, device=d)
        self.omega_scale = wp.ones(n, dtype=f32, device=d)
        self.foot_targets = wp.array(np.tile(self.nominal_feet[None].astype(np.float32), (n, 1, 1)),
                                     dtype=wp.vec3, device=d)
        self.q_target = wp.zeros((n, NUM_JOINTS), dtype=f32, device=d)
        self.torque = wp.zeros((n, NUM_JOINTS), dtype=f32, device=d)
        self.overflow = wp.zeros(n, dtype=wp.int32, device=d)
        self.joint_work = wp.zeros(n, dtype=f32, device=d)  # J done by the joint torques in the last policy step
        self.ik_clamped = wp.zeros(n, dtype=wp.int32, device=d)
        self.reset_mask_i32 = wp.zeros(n, dtype=wp.int32, device=d)
        self.phase0 = wp.zeros(n, dtype=f32, device=d)
        self.fk_mask = wp.zeros(n, dtype=wp.bool, device=d)
        self.world_mask = wp.zeros(n + 1, dtype=wp.bool, device=d)
        self._mask_views = {"fk": wp.to_torch(self.fk_mask), "world": wp.to_torch(self.world_mask),
                            "cpg": wp.to_torch(self.reset_mask_i32), "phase0": wp.to_torch(self.phase0)}
        self._reset_graph = None
        self.views = TorchViews(
            joint_q=wp.to_torch(self.state.joint_q).view(n, COORDS_PER_WORLD),
            joint_qd=wp.to_torch(self.state.joint_qd).view(n, DOFS_PER_WORLD),
            contact_force=wp.to_torch(self.sensor.total_force).view(n, BODIES_PER_WORLD, 3),
            torque=wp.to_torch(self.torque), q_target=wp.to_torch(self.q_target),
            foot_targets=wp.to_torch(self.foot_targets).view(n, NUM_LEGS, 3),
            cpg_x=wp.to_torch(self.cpg_x), cpg_y=wp.to_torch(self.cpg_y), phases=wp.to_torch(self.phases),
            phase_from=wp.to_torch(self.phase_from), phase_to=wp.to_torch(self.phase_to),
            gait_progress=wp.to_torch(self.gait_progress), k1=wp.to_torch(self.k1),
            d_step=wp.to_torch(self.d_step), phi=wp.to_torch(self.phi),
            omega_scale=wp.to_torch(self.omega_scale), overflow=wp.to_torch(self.overflow),
            ik_clamped=wp.to_torch(self.ik_clamped), gain_scale=wp.to_torch(self.gain_scale),
            joint_work=wp.to_torch(self.joint_work))
        self.nominal_q = self._nominal_joint_angles()

    def _nominal_joint_angles(self) -> torch.Tensor:
        """Joint angles of the nominal stance, from the same IK kernel the controller uses."""
        inverse_kinematics(self.foot_targets, self.geometry, self.q_lower, self.q_upper, self.q_target)
        return wp.to_torch(self.q_target)[0].clone()

    # ---------------------------------------------------------------- stepping
    def _substeps(self) -> None:
        """The 1 kHz controller + physics loop of one policy step (Warp launches only)."""
        dt = self.cfg.sim.dt
        self.overflow.zero_()
        self.ik_clamped.zero_()
        self.joint_work.zero_()
        last = self.cfg.sim.substeps - 1
        for i in range(self.cfg.sim.substeps):
            observables = self.observables if i == last else self.overflow_observables
            if self.action_term.uses_cpg:
                gait_blend(self.phase_from, self.phase_to, self.gait_progress, self.gait_rate, self.phases)
                cpg_step(self.cpg_x, self.cpg_y, self.phases, self.cpg_params, dt,
                         self.omega_scale if self.action_term.modulates_frequency else None)
                foot_mapping(self.cpg_x, self.cpg_y, self.k1, self.d_step, self.phi, self.cfg.action.k2,
                             self.nominal, self.foot_targets)
            inverse_kinematics(self.foot_targets, self.geometry, self.q_lower, self.q_upper, self.q_target,
                               self.ik_clamped)
            pd_torque(self.state.joint_q, self.state.joint_qd, self.q_target, self.kp, self.kd, self.effort,
                      self.gain_scale, self.control.joint_f, self.torque, COORDS_PER_WORLD, 7, DOFS_PER_WORLD, 6)
            self.solver.step(self.state, self.state, self.control, self.contacts, dt, observables=observables)
            accumulate_joint_work(self.state.joint_qd, self.torque, DOFS_PER_WORLD, 6, dt, self.joint_work)
            if not self.mujoco_c:
                accumulate_overflow(observables.overflow, self.overflow)
        self.sensor.update(self.state, self.contacts, observables=self.observables)

    def step(self, inline: bool = False) -> None:
        """Advance one policy step: replay the recorded graph (recorded on the first call).

        inline: issue the launches directly, for a caller that records them into its own graph.
        """
        self._graph = self._run_recorded(self._substeps, self._graph, inline)

    def _run_recorded(self, launches: Callable[[], None], graph: wp.Graph | None,
                      inline: bool) -> wp.Graph | None:
        """Run `launches` once: directly (inline, or graphs off), else as a graph recorded on the first
        call and replayed on later ones. Returns the graph for the caller to keep."""
        if inline or not self.use_graph:
            launches()
            return graph
        if graph is None:
            launches()  # this call's work, eager: it compiles every kernel, which capture must not do
            with wp.ScopedCapture(device=self.device) as capture:
                launches()  # recorded, not executed
            return capture.graph
        wp.capture_launch(graph)
        return graph

    # ---------------------------------------------------------------- resets
    def reset_worlds(self, mask: torch.Tensor, phase0: torch.Tensor, inline: bool = False) -> None:
        """After the env wrote joint_q/joint_qd of the masked worlds: FK, solver buffers, CPG state.

        In that order: forward kinematics from the new joint state, then the solver's carried
        buffers (warm start, applied forces) of those worlds, then the oscillators. The three are
        Warp launches on persistent masks, replayed as one graph like the substep loop.
        """
        self._mask_views["fk"].copy_(mask)
        self._mask_views["world"][:-1].copy_(mask)
        self._mask_views["cpg"].copy_(mask)
        self._mask_views["phase0"].copy_(phase0)
        self._reset_graph = self._run_recorded(self._reset_launches, self._reset_graph, inline)

    def _reset_launches(self) -> None:
        newton.eval_fk(self.model, self.state.joint_q, self.state.joint_qd, self.state, mask=self.fk_mask)
        if self.mujoco_c:  # one MjData for all robots: clear the reset robots' rows only, as the per-world reset does
            rows = self._mask_views["fk"].cpu().numpy()
            for buffer in (self.solver.mj_data.qacc_warmstart, self.solver.mj_data.qfrc_applied):
                buffer.reshape(self.num_envs, DOFS_PER_WORLD)[rows] = 0.0
        else:
            self.solver.reset(self.state, world_mask=self.world_mask, flags=newton.StateFlags.NONE)
        if self.action_term.uses_cpg:  # a reset robot keeps its gait, its blend done: it starts locked in it
            gait_settle(self.reset_mask_i32, self.phase_from, self.phase_to, self.gait_progress, self.phases)
            cpg_reset(self.cpg_x, self.cpg_y, self.reset_mask_i32, self.phase0, self.phases, self.cfg.cpg.mu)

    # ---------------------------------------------------------------- diagnostics
    def physics_steps(self) -> None:
        """`substeps` bare solver steps in place, with the torques and contacts as they are: the
        physics alone, without controller or sensor (the benchmark's ceiling records this)."""
        for _ in range(self.cfg.sim.substeps):
            self.solver.step(self.state, self.state, self.control, self.contacts, self.cfg.sim.dt)

    def carried_tensors(self) -> dict[str, torch.Tensor]:
        """Zero-copy views of what one physics step carries to the next: joint state, the solver's warm
        start (MuJoCo-Warp only) and the oscillators; writing them restores a snapshot."""
        out = {"joint_q": self.views.joint_q, "joint_qd": self.views.joint_qd}
        if not self.mujoco_c:
            out["qacc_warmstart"] = wp.to_torch(self.solver.mjw_data.qacc_warmstart)
        out.update(cpg_x=self.views.cpg_x, cpg_y=self.views.cpg_y)
        return out

    def contact_counts(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(contacts, constraint rows) per world after the last physics step, float (N,), on the device with
        no host sync: the numbers nconmax and njmax (per-world budgets) are sized by. MuJoCo-Warp only."""
        self._require_mujoco_warp("contact_counts")
        if getattr(self, "_count_views", None) is None:
            data = self.solver.mjw_data
            worldid = wp.to_torch(data.contact.worldid)
            self._count_views = (wp.to_torch(data.nacon), worldid, wp.to_torch(data.nefc),
                                 torch.arange(worldid.shape[0], device=worldid.device))
        nacon, worldid, nefc, slot = self._count_views
        valid = (slot < nacon[0]).float()
        world = worldid.long().clamp(0, self.num_envs - 1)
        per_world = torch.zeros(self.num_envs, device=valid.device).index_add_(0, world, valid)
        return per_world, nefc.float()

    def solver_iterations(self) -> torch.Tensor:
        """Solver iterations of each world's last physics step, float (N,), on the device with no host sync.
        A GPU launch iterates until its slowest world has converged, so the max is what the step pays."""
        self._require_mujoco_warp("solver_iterations")
        return wp.to_torch(self.solver.mjw_data.solver_niter).float()

    def _require_mujoco_warp(self, method: str) -> None:
        if self.mujoco_c:
            raise ValueError(f"{method}() reads MuJoCo-Warp's buffers; sim.backend is 'mujoco_c'")

    def mechanical_energy(self) -> torch.Tensor:
        """Each robot's kinetic + potential (+ rotor) energy after the last physics step, J (N,): one launch,
        no host sync (a reused buffer: clone what must outlive the next call). hexwarp.envs.energy audits it."""
        if getattr(self, "_energy_launch", None) is None:
            m = self.model
            self._energy = wp.zeros(self.num_envs, dtype=wp.float32, device=self.device)
            self._energy_launch = mechanical_energy(self.state.body_q, self.state.body_qd, m.body_mass,
                                                    m.body_inertia, m.body_com, m.body_world, m.gravity,
                                                    self.state.joint_qd, m.joint_armature, BODIES_PER_WORLD,
                                                    DOFS_PER_WORLD, self._energy, record_cmd=True)
            self._energy_view = wp.to_torch(self._energy)
        self._energy_launch.launch()
        return self._energy_view

    def robot_mass(self) -> torch.Tensor:
        """Each robot's total mass, kg (N,), as the model holds it now (a randomised base mass included)."""
        return wp.to_torch(self.model.body_mass).view(self.num_envs, BODIES_PER_WORLD).sum(dim=1)

    def solver_time(self) -> np.ndarray:
        """Each world's simulated time as the solver counts it, s (host copy: a diagnostic, it syncs)."""
        if self.mujoco_c:
            return np.full(self.num_envs, float(self.solver.mj_data.time))
        return self.solver.mjw_data.time.numpy()
