"""Action terms: how a clipped policy output becomes the controller's inputs, one object per mode.

- cpg_rl (the paper's method): 8 numbers → k1 per leg, d_step, φ of the foot mapping.
- foot_rl (the paper's RL baseline): 18 numbers → foot offsets around the nominal stance.
- cpg (plain CPG): fixed mapping parameters; the policy output is ignored.
- cpg_rl_freq (beyond the paper): cpg_rl's 8 numbers and a 9th that scales the oscillators' omega
  per robot within ``action.omega_scale_range``, so the policy also sets the stepping frequency.
Each range is affine in the clipped output: a = -1 gives the low end, +1 the high end. The action
spaces are the paper's; the ranges are chosen here for this robot (`ActionCfg`, robots/README.md).

The sim, the env, the task registry and the ONNX export pick the term once from ``cfg.action.mode``
(``make_action_term``) and ask it what the mode does, instead of comparing mode strings.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np
import torch

from hexwarp.envs.config import ACTION_MODE_FACTS, ActionCfg
from hexwarp.robot.rules import cpg_rl_envelope, locked_cycle

if TYPE_CHECKING:
    from hexwarp.envs.views import TorchViews


class ActionTerm:
    """One action mode: its size, whether the oscillator runs, and its writes into the sim's buffers.

    apply/reset write in place into preallocated views, so both can run inside a captured CUDA graph.
    """

    mode: ClassVar[str]
    description: ClassVar[str]  # this and the next two: the mode's ACTION_MODE_FACTS (hexwarp.envs.config)
    uses_policy: ClassVar[bool]  # a policy produces the actions (the task is trainable)
    paper_method: ClassVar[bool]  # one of the paper's three methods (the task registry's grid)
    num_actions: ClassVar[int]
    uses_cpg: ClassVar[bool]  # the Hopf oscillators and the foot mapping run every substep
    modulates_frequency: ClassVar[bool] = False  # apply writes views.omega_scale (the CPG's per-robot omega factor)

    def __init_subclass__(cls, **kwargs) -> None:
        """A term that names its mode takes what the config's table says of that mode (one source for both)."""
        super().__init_subclass__(**kwargs)
        if "mode" in cls.__dict__:
            facts = ACTION_MODE_FACTS[cls.mode]
            cls.description, cls.uses_policy = facts.description, facts.uses_policy
            cls.paper_method = facts.paper_method

    def __init__(self, cfg: ActionCfg, device: torch.device | str = "cpu") -> None:
        if cfg.mode != self.mode:
            raise ValueError(f"action.mode = {cfg.mode!r} given to the {self.mode!r} action term")
        self.cfg = cfg
        self.device = torch.device(device)

    @classmethod
    def stride_envelope(cls, cfg: ActionCfg) -> tuple[np.ndarray, ...]:
        """What the robot's build-time reach check sweeps: (d_step, phi, k1) samples and the oscillator's
        (x, y) over its cycle. The default: the nominal stance only (foot_rl; the IK clamps its offsets)."""
        zero = np.zeros(1)
        return zero, zero, zero, zero, zero

    def start(self, views: TorchViews) -> None:
        """Once after build: the controller inputs that stay fixed for the whole run (none by default)."""

    def apply(self, actions: torch.Tensor, views: TorchViews, nominal_feet: torch.Tensor) -> None:
        """Write the controller inputs for the next policy step; actions arrive clipped to ±clip."""
        raise NotImplementedError

    def reset(self, mask: torch.Tensor, views: TorchViews, nominal_feet: torch.Tensor) -> None:
        """After the masked worlds were reset: clear what this term carries between steps (nothing by default)."""


class CpgRlTerm(ActionTerm):
    mode = "cpg_rl"
    num_actions = 8
    uses_cpg = True

    @classmethod
    def stride_envelope(cls, cfg: ActionCfg) -> tuple[np.ndarray, ...]:
        """Every stride length, direction and lift of the action ranges over the whole cycle."""
        return cpg_rl_envelope(cfg.d_step_range, cfg.phi_range, cfg.k1_range)

    def __init__(self, cfg: ActionCfg, device: torch.device | str = "cpu") -> None:
        super().__init__(cfg, device)
        # offset and slope of a in [-clip, clip] -> [lo, hi] for each output, so the whole map is one fused
        # multiply-add; made once on the device (a tensor built from a list every step would be a blocking
        # host-to-device copy)
        ranges = self.ranges(cfg)
        lo = torch.tensor([r[0] for r in ranges], dtype=torch.float64)
        hi = torch.tensor([r[1] for r in ranges], dtype=torch.float64)
        half = 0.5 * (hi - lo)
        self.offset, self.slope = (lo + half).float().to(self.device), (half / cfg.clip).float().to(self.device)

    @classmethod
    def ranges(cls, cfg: ActionCfg) -> tuple[tuple[float, float], ...]:
        """The (low, high) range of each output, in action order."""
        return (cfg.k1_range,) * 6 + (cfg.d_step_range, cfg.phi_range)

    def apply(self, actions: torch.Tensor, views: TorchViews, nominal_feet: torch.Tensor) -> None:
        self._write(torch.addcmul(self.offset, actions, self.slope), views)

    def _write(self, mapped: torch.Tensor, views: TorchViews) -> None:
        views.k1.copy_(mapped[:, :6])
        views.d_step.copy_(mapped[:, 6])
        views.phi.copy_(mapped[:, 7])

    def export_gait(self, a: torch.Tensor | None, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """ONNX export: (k1 [B, 6], d_step [B, 1], phi [B, 1]) from a = clipped actions / clip."""
        return (_affine(a[:, :6], self.cfg.k1_range), _affine(a[:, 6:7], self.cfg.d_step_range),
                _affine(a[:, 7:8], self.cfg.phi_range))


class CpgRlFreqTerm(CpgRlTerm):
    """cpg_rl plus the oscillator frequency: output 9 scales cpg.omega per robot (action.omega_scale_range).

    The scale changes how fast each robot's six oscillators turn, not the path a foot takes, so the
    reach check is cpg_rl's. At the range's midpoint (output 0 with the default range) the scale is
    exactly 1 and the robot moves bit for bit as under cpg_rl.
    """

    mode = "cpg_rl_freq"
    num_actions = 9
    modulates_frequency = True

    @classmethod
    def ranges(cls, cfg: ActionCfg) -> tuple[tuple[float, float], ...]:
        return super().ranges(cfg) + (cfg.omega_scale_range,)

    def _write(self, mapped: torch.Tensor, views: TorchViews) -> None:
        super()._write(mapped, views)
        views.omega_scale.copy_(mapped[:, 8])

    def export_gait(self, a: torch.Tensor | None, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """ONNX export: cpg_rl's (k1, d_step, phi) and the omega scale [B, 1]."""
        return (*super().export_gait(a, x), _affine(a[:, 8:9], self.cfg.omega_scale_range))


class FootRlTerm(ActionTerm):
    mode = "foot_rl"
    num_actions = 18
    uses_cpg = False

    def __init__(self, cfg: ActionCfg, device: torch.device | str = "cpu") -> None:
        super().__init__(cfg, device)
        # metres of offset per unit of (clipped) action, per axis; made once like CpgRlTerm's map
        self.slope = torch.tensor([s / cfg.clip for s in cfg.foot_offset_scale], device=self.device)

    def apply(self, actions: torch.Tensor, views: TorchViews, nominal_feet: torch.Tensor) -> None:
        views.foot_targets.copy_(nominal_feet + actions.view(-1, 6, 3) * self.slope)

    def reset(self, mask: torch.Tensor, views: TorchViews, nominal_feet: torch.Tensor) -> None:
        """A reset world stands on the nominal stance until its first action."""
        views.foot_targets.copy_(torch.where(mask[:, None, None], nominal_feet.expand_as(views.foot_targets),
                                             views.foot_targets))

    def export_feet(self, a: torch.Tensor, nominal: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        """ONNX export: foot targets [B, 6, 3] from a = clipped actions / clip and the offset scale."""
        return nominal + a.view(-1, 6, 3) * scale


class CpgTerm(ActionTerm):
    mode = "cpg"
    num_actions = 8  # the env keeps cpg_rl's action size; the actions are ignored
    uses_cpg = True

    @classmethod
    def stride_envelope(cls, cfg: ActionCfg) -> tuple[np.ndarray, ...]:
        """The fixed parameters over the whole cycle."""
        return np.array([cfg.fixed_d_step]), np.array([cfg.fixed_phi]), np.array([cfg.fixed_k1]), *locked_cycle()

    def start(self, views: TorchViews) -> None:
        views.k1.fill_(self.cfg.fixed_k1)
        views.d_step.fill_(self.cfg.fixed_d_step)
        views.phi.fill_(self.cfg.fixed_phi)

    def apply(self, actions: torch.Tensor, views: TorchViews, nominal_feet: torch.Tensor) -> None:
        """Nothing: the parameters were written once by start."""

    def export_gait(self, a: torch.Tensor | None, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return (torch.full_like(x, float(self.cfg.fixed_k1)), torch.full_like(x[:, :1], float(self.cfg.fixed_d_step)),
                torch.full_like(x[:, :1], float(self.cfg.fixed_phi)))


def _affine(a: torch.Tensor, r: tuple[float, float]) -> torch.Tensor:
    lo, hi = r
    return lo + (a + 1.0) * (0.5 * (hi - lo))


ACTION_TERMS: dict[str, type[ActionTerm]] = {t.mode: t for t in (CpgRlTerm, FootRlTerm, CpgTerm, CpgRlFreqTerm)}


def action_term_class(mode: str) -> type[ActionTerm]:
    """The term class of an action mode (no device work: the task registry asks it without building)."""
    if mode not in ACTION_TERMS:
        raise ValueError(f"action.mode = {mode!r} is not an action mode; valid: {', '.join(ACTION_TERMS)}")
    return ACTION_TERMS[mode]


def make_action_term(cfg: ActionCfg, device: torch.device | str = "cpu") -> ActionTerm:
    """The term of ``cfg.mode``, with its per-step constants on ``device``."""
    return action_term_class(cfg.mode)(cfg, device)


def validate_actions(actions: torch.Tensor, num_envs: int, num_actions: int, device: torch.device) -> None:
    """Shape, dtype and device problems are caller bugs: fail loudly instead of broadcasting."""
    if not isinstance(actions, torch.Tensor):
        raise TypeError(f"actions must be a torch.Tensor of shape ({num_envs}, {num_actions}), got {type(actions).__name__}")
    if tuple(actions.shape) != (num_envs, num_actions):
        raise ValueError(f"actions have shape {tuple(actions.shape)}, expected ({num_envs}, {num_actions})")
    if not actions.is_floating_point():
        raise TypeError(f"actions must be a floating-point tensor, got {actions.dtype}")
    if actions.device != device:
        raise ValueError(f"actions are on {actions.device}, the env runs on {device}")
