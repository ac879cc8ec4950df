"""Domain randomisation and disturbances, as event terms in the style of Isaac Lab and mjlab.

Every term is off by default (the paper's tasks); the `*_dr` tasks switch them all on. Terms:

- reset terms, drawn per world when that world starts an episode (only the reset worlds draw new
  values; the others keep theirs): `friction` (sliding friction of every contact of the world),
  `base_mass` (mass added to the base and a shift of its centre of mass), `gains` (PD kp and kd
  scale, motor strength: torque and torque limit), `latency` (actions applied 0-2 policy steps late);
- interval terms, on a per-world timer: `push` (a kick to the base's horizontal velocity every few
  seconds, legged_gym's push_robots);
- step terms: `obs_noise` (uniform noise on the proprioceptive observations, legged_gym's scales).
Their switches and ranges are hexwarp.envs.config.RandomizationCfg.

Everything runs in torch or Warp on the env's device with no host sync, so the env step, resets
included, can still be recorded as one CUDA graph (tests/envs/test_randomization.py checks it on CUDA). The model parameters (friction, mass, centre of mass)
are written straight into the solver's per-world MuJoCo-Warp arrays (`geom_friction`, `body_mass`,
`body_ipos`, `body_inertia`, `body_subtreemass`) instead of through `solver.notify_model_changed`:
that call converts all N worlds and, for masses, reruns MuJoCo's `set_const` over all of them (10 ms
for 2 worlds on a CPU, measured), and a masked step that resets some world every step would pay it
every step. The price of the direct write: MuJoCo's derived constraint weights (`body_invweight0`,
`dof_invweight0`, which set how soft contacts and limits regularise, not the dynamics) keep their
nominal-mass values. Measured against notify_model_changed for +1 kg on the base: the base's weights
move 9.2 % (translation) / 4.3 % (rotation), the feet's (the bodies that touch the ground) 0.2 % /
0.5 %, the joints' at most 1.7 %. Newton's own copy of the base's mass, CoM and inertia is kept in
step, so a later `notify_model_changed(BODY_INERTIAL_PROPERTIES)` reproduces the drawn values; one with
SHAPE_PROPERTIES would put the nominal friction back (Newton's ground shape is one for all worlds, so
its friction cannot be per world there). Nothing in hexwarp calls either; `Randomizer.apply` rewrites.
The ground's friction is part of every world's contact pair (MuJoCo takes the larger of the two
geoms' frictions), so `friction` sets every geom of the world, ground included. MuJoCo C (sim.backend
= "mujoco_c") holds one model for all robots, so the two model terms need mujoco_warp.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch
import warp as wp

from hexwarp.config_check import BuildCheckError
from hexwarp.robot.layout import NUM_JOINTS

if TYPE_CHECKING:
    from hexwarp.envs.config import RandomizationCfg
    from hexwarp.envs.sim import HexapodSim

__all__ = ["Randomizer", "add_obs_noise", "delay_actions", "push_base", "resample",
           "uniform", "write_base_inertial", "write_friction"]

BASE = 1  # the base's MuJoCo body index in each world (0 is the world body)
SEED_OFFSET = 1_000_003  # the randomizer's generator is seeded env seed + this


# ---------------------------------------------------------------------------------------------- term functions
def uniform(lo: float, hi: float, shape: tuple[int, ...], generator: torch.Generator,
            device: torch.device) -> torch.Tensor:
    """Uniform in [lo, hi) per element (lo == hi gives exactly lo)."""
    return lo + (hi - lo) * torch.rand(shape, generator=generator, device=device)


def resample(mask: torch.Tensor, current: torch.Tensor, drawn: torch.Tensor) -> None:
    """current[w] = drawn[w] for the masked worlds, in place (a masked write: no host sync)."""
    m = mask.view(-1, *([1] * (current.dim() - 1)))
    current.copy_(torch.where(m, drawn, current))


def write_friction(geom_friction: torch.Tensor, friction: torch.Tensor) -> None:
    """Sliding friction of every geom of each world, (N, geoms, 3) <- (N,): the contact's is then this."""
    geom_friction[:, :, 0].copy_(friction[:, None].expand_as(geom_friction[:, :, 0]))


def write_base_inertial(mj: dict[str, torch.Tensor], nominal: dict[str, torch.Tensor], added_mass: torch.Tensor,
                        com_shift: torch.Tensor) -> None:
    """Base mass, CoM and inertia of each world, and the subtree masses MuJoCo sums the CoM with.

    The inertia is scaled with the mass (same radius of gyration, Isaac Lab's recompute_inertia); the
    base is the root of the robot, so its subtree and the world body's carry the added mass too.
    """
    mass = nominal["mass"] + added_mass
    ratio = (mass / nominal["mass"])[:, None]
    mj["body_mass"][:, BASE].copy_(mass)
    mj["body_ipos"][:, BASE].copy_(nominal["ipos"] + com_shift)
    mj["body_inertia"][:, BASE].copy_(nominal["inertia"] * ratio)
    mj["body_subtreemass"][:, :BASE + 1].copy_(nominal["subtreemass"] + added_mass[:, None])
    # Newton's own copy, kept in step: its joint_qd <-> MuJoCo qvel conversion reads the base's CoM offset,
    # and notify_model_changed(BODY_INERTIAL_PROPERTIES) converts from it
    mj["newton_com"][:, 0].copy_(nominal["newton_com"] + com_shift)
    mj["newton_mass"][:, 0].copy_(mass)
    mj["newton_inv_mass"][:, 0].copy_(1.0 / mass)
    mj["newton_inertia"][:, 0].copy_(nominal["newton_inertia"] * ratio[:, :, None])
    mj["newton_inv_inertia"][:, 0].copy_(nominal["newton_inv_inertia"] / ratio[:, :, None])


def push_base(joint_qd: torch.Tensor, due: torch.Tensor, kick: torch.Tensor) -> None:
    """Add `kick` (N, 2) to the world-frame base vx, vy of the worlds that are due (Isaac Lab's
    push_by_setting_velocity, adding rather than replacing)."""
    v = joint_qd[:, :2]
    v.copy_(torch.where(due[:, None], v + kick, v))


def delay_actions(history: torch.Tensor, actions: torch.Tensor, latency: torch.Tensor) -> torch.Tensor:
    """Push `actions` into the (N, L + 1, A) history (newest first) and return, per world, the entry
    `latency[w]` steps old: latency 0 is this step's action."""
    history[:, 1:].copy_(history[:, :-1].clone())
    history[:, 0].copy_(actions)
    index = latency.view(-1, 1, 1).expand(-1, 1, history.shape[2])
    return history.gather(1, index).squeeze(1)


def add_obs_noise(obs: torch.Tensor, half_width: torch.Tensor, clip: float, generator: torch.Generator) -> torch.Tensor:
    """obs + U(-w, w) per entry (w = 0 leaves the entry exactly as it was), clipped like the observation."""
    noise = (2.0 * torch.rand(obs.shape, generator=generator, device=obs.device) - 1.0) * half_width
    return torch.clamp(obs + noise, -clip, clip)


# ---------------------------------------------------------------------------------------------- the env's terms
class Randomizer:
    """The per-world randomised parameters of one env, and the hooks the env step calls.

    `params` holds one tensor per drawn quantity (N leading), all on the env's device: friction (N,),
    added_mass (N,), com_shift (N, 3), gain_scale (N, 3: kp, kd, strength; the PD kernel's own buffer),
    latency (N,) long, push_timer (N,) policy steps to the next push. With every term off nothing is
    drawn or written, so the env is bit-identical to one without randomisation.
    """

    def __init__(self, cfg: RandomizationCfg, sim: HexapodSim, seed: int, *, num_actions: int,
                 num_obs: int, obs_scales: tuple[float, float, float, float], obs_clip: float, policy_dt: float,
                 nominal_friction: float) -> None:
        self.cfg = cfg
        self.device = dev = wp.device_to_torch(sim.device)
        # its own stream of random numbers: switching a term on leaves the env's commands, spawn points and
        # phases as they were at the same seed (the env registers it with its CUDA graph and checkpoints)
        self.generator = torch.Generator(device=dev)
        self.generator.manual_seed(seed + SEED_OFFSET)
        self.num_envs = n = sim.num_envs
        self.policy_dt, self.obs_clip = policy_dt, obs_clip
        if (cfg.friction or cfg.base_mass) and sim.mujoco_c:
            name = "friction" if cfg.friction else "base_mass"
            raise ValueError(f"randomization.{name} = True: writes MuJoCo-Warp's per-world model arrays; "
                             "sim.backend = 'mujoco_c' has one model for all robots (use sim.backend=mujoco_warp)")
        self.params: dict[str, torch.Tensor] = {
            "friction": torch.full((n,), float(nominal_friction), device=dev),
            "added_mass": torch.zeros(n, device=dev), "com_shift": torch.zeros(n, 3, device=dev),
            "gain_scale": sim.views.gain_scale,
            "latency": torch.zeros(n, dtype=torch.long, device=dev),
            "push_timer": torch.zeros(n, dtype=torch.long, device=dev)}
        self.last_push = torch.zeros(n, 2, device=dev)  # the kick of the last step (0 where none)
        self._joint_qd = sim.views.joint_qd
        self._mj: dict[str, torch.Tensor] = {}
        if cfg.friction or cfg.base_mass:
            self._bind_model(sim)
        if cfg.base_mass and not float(self._nominal["mass"][0]) + cfg.added_mass_range[0] > 0.0:
            raise BuildCheckError(f"randomization.added_mass_range = {cfg.added_mass_range}: the base "
                                  f"({float(self._nominal['mass'][0]):g} kg) would have a mass <= 0")
        self._com_half_width = torch.tensor(cfg.com_shift, device=dev)  # made once: a copy per use would sync
        self.history = torch.zeros(n, cfg.latency_steps[1] + 1 if cfg.latency else 1, num_actions, device=dev)
        self.noise_half_width = self._noise_vector(num_obs, obs_scales) if cfg.obs_noise else None

    def _bind_model(self, sim: HexapodSim) -> None:
        """Zero-copy torch views of the solver's per-world arrays, and their nominal values."""
        m, n = sim.solver.mjw_model, self.num_envs
        views = {k: wp.to_torch(getattr(m, k)) for k in ("geom_friction", "body_mass", "body_ipos", "body_inertia",
                                                         "body_subtreemass")}
        for k, v in views.items():
            if v.shape[0] != n:
                raise RuntimeError(f"the solver's {k} has {v.shape[0]} worlds, not {n}: it is not batched per world")
        model = sim.model
        views["newton_com"] = wp.to_torch(model.body_com).view(n, -1, 3)
        views["newton_mass"] = wp.to_torch(model.body_mass).view(n, -1)
        views["newton_inv_mass"] = wp.to_torch(model.body_inv_mass).view(n, -1)
        views["newton_inertia"] = wp.to_torch(model.body_inertia).view(n, -1, 3, 3)
        views["newton_inv_inertia"] = wp.to_torch(model.body_inv_inertia).view(n, -1, 3, 3)
        self._mj = views
        self._nominal = {"mass": views["body_mass"][:, BASE].clone(), "ipos": views["body_ipos"][:, BASE].clone(),
                         "inertia": views["body_inertia"][:, BASE].clone(),
                         "subtreemass": views["body_subtreemass"][:, :BASE + 1].clone(),
                         "newton_com": views["newton_com"][:, 0].clone(),
                         "newton_inertia": views["newton_inertia"][:, 0].clone(),
                         "newton_inv_inertia": views["newton_inv_inertia"][:, 0].clone()}

    def _noise_vector(self, num_obs: int, obs_scales: tuple[float, float, float, float]) -> torch.Tensor:
        """Per-entry noise half-widths in the row layout of kernels/observations.py; the commands, the last
        actions and anything appended after the proprioception get none."""
        lin, ang, grav, jpos, jvel = self.cfg.obs_noise_scales
        s_lin, s_ang, s_jpos, s_jvel = obs_scales
        nj = NUM_JOINTS
        w = torch.zeros(num_obs)
        w[0:3], w[3:6] = lin * s_lin, ang * s_ang
        w[6:6 + nj], w[6 + nj:6 + 2 * nj] = jpos * s_jpos, jvel * s_jvel
        w[6 + 2 * nj:9 + 2 * nj] = grav
        return w.to(self.device)

    # ------------------------------------------------------------------ hooks the env calls
    def reset(self, mask: torch.Tensor) -> None:
        """Draw the reset terms for the masked worlds and write the model parameters."""
        c, n, g, dev = self.cfg, self.num_envs, self.generator, self.device
        p = self.params
        if c.friction:
            resample(mask, p["friction"], uniform(*c.friction_range, (n,), g, dev))
        if c.base_mass:
            resample(mask, p["added_mass"], uniform(*c.added_mass_range, (n,), g, dev))
            shift = (2.0 * torch.rand(n, 3, generator=g, device=dev) - 1.0) * self._com_half_width
            resample(mask, p["com_shift"], shift)
        if c.gains:
            drawn = torch.stack([uniform(*r, (n,), g, dev) for r in
                                 (c.kp_scale_range, c.kd_scale_range, c.motor_strength_range)], dim=1)
            resample(mask, p["gain_scale"], drawn)
        if c.latency:
            lo, hi = c.latency_steps
            resample(mask, p["latency"], torch.randint(lo, hi + 1, (n,), generator=g, device=dev))
            self.history.mul_((~mask).view(-1, 1, 1).to(self.history.dtype))  # a new episode has no past actions
        if c.push:
            resample(mask, p["push_timer"], self._push_interval())
        self.apply()

    def apply(self) -> None:
        """Write the drawn model parameters into the solver's arrays (every world: idempotent for the
        worlds that kept theirs; a handful of small device copies)."""
        if self.cfg.friction:
            write_friction(self._mj["geom_friction"], self.params["friction"])
        if self.cfg.base_mass:
            write_base_inertial(self._mj, self._nominal, self.params["added_mass"], self.params["com_shift"])

    def delay(self, actions: torch.Tensor) -> torch.Tensor:
        """The actions to apply this step: the policy's, `latency` steps late (unchanged when off)."""
        if not self.cfg.latency:
            return actions
        return delay_actions(self.history, actions, self.params["latency"])

    def interval(self) -> None:
        """Before the physics of a policy step: push the worlds whose timer ran out, re-arm their timers."""
        if not self.cfg.push:
            return
        timer = self.params["push_timer"]
        timer.sub_(1)
        due = timer <= 0
        vx, vy = self.cfg.push_velocity
        kick = torch.stack([uniform(-vx, vx, (self.num_envs,), self.generator, self.device),
                            uniform(-vy, vy, (self.num_envs,), self.generator, self.device)], dim=1)
        self.last_push.copy_(torch.where(due[:, None], kick, torch.zeros_like(kick)))
        push_base(self._joint_qd, due, kick)
        resample(due, timer, self._push_interval())

    def observe(self, obs: torch.Tensor) -> torch.Tensor:
        """The observation with noise added (the same tensor when off)."""
        if self.noise_half_width is None:
            return obs
        return add_obs_noise(obs, self.noise_half_width, self.obs_clip, self.generator)

    def set(self, name: str, values: torch.Tensor | float) -> None:
        """Set a drawn parameter of every world by hand (evaluations: a friction sweep), and write it."""
        if name not in self.params:
            raise KeyError(f"unknown randomised parameter {name!r}; valid: {', '.join(self.params)}")
        target = self.params[name]
        target.copy_(torch.as_tensor(values, device=self.device).to(target.dtype).expand_as(target))
        self.apply()

    def _push_interval(self) -> torch.Tensor:
        """Policy steps to the next push, drawn in push_interval_s (at least 1)."""
        seconds = uniform(*self.cfg.push_interval_s, (self.num_envs,), self.generator, self.device)
        return torch.clamp(torch.round(seconds / self.policy_dt), min=1).long()

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self, block: slice = slice(None)) -> dict[str, Any]:
        """The draws and timers of the robots in ``block`` (all by default) and the shared generator."""
        return {"generator": self.generator.get_state(),
                "params": {k: v[block].clone() for k, v in self.params.items()},
                "history": self.history[block].clone(), "last_push": self.last_push[block].clone()}

    def load_state_dict(self, d: dict[str, Any], block: slice = slice(None)) -> None:
        """Restore in place (the PD kernel and the captured graph keep their buffers), then rewrite the model."""
        self.generator.set_state(d["generator"].cpu())
        for k, v in d["params"].items():
            self.params[k][block].copy_(v.to(self.device))
        self.history[block].copy_(d["history"].to(self.device))
        self.last_push[block].copy_(d["last_push"].to(self.device))
        self.apply()
