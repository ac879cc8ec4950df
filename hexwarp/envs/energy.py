"""Energy audit: how much mechanical energy a robot gained in one policy step that its joints did not put in.

Contacts only take energy out (a soft contact stores a little and gives it back), so a robot's energy
can rise by at most the work of its joint torques. A contact solver that throws a body breaks that
balance; a robot that tumbles down a steep face does not (it turns potential into kinetic energy), however
fast and high it goes. This is what tells a simulation failure from a policy failure, where a speed or
height threshold calls both "thrown". The energy and the work are hexwarp.kernels.energy's; robots/README.md
("Thrown or fallen") has the measurements the threshold rests on.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch is imported where it is used: the scoring tools read the threshold without it
    import torch

    from hexwarp.envs.hexapod_env import HexapodEnv

THROWN_ENERGY_J_PER_KG = 1.0
"""An energy gain above this, per kg of robot and in one policy step, was not the joints' doing: the
contacts threw the robot (robots/README.md, "Thrown or fallen", for where it sits between falls and throws)."""


class EnergyAudit:
    """Per robot and policy step: the energy gain the joints do not explain, J/kg (N,).

    Make it at the state a rollout starts from, then call :meth:`update` after every env.step with that
    step's dones. Robots reset in the step get 0 (their energy jumped to the spawn's) and are audited from
    the next step on. No host sync: it runs inside a rollout on the GPU as it does on the CPU.
    """

    def __init__(self, env: HexapodEnv) -> None:
        self.env = env
        self.energy = env.mechanical_energy().clone()

    def update(self, dones: torch.Tensor) -> torch.Tensor:
        import torch

        energy = self.env.mechanical_energy()
        gain = (energy - self.energy - self.env.joint_work()) / self.env.robot_mass()
        self.energy.copy_(energy)
        return torch.where(dones, torch.zeros_like(gain), gain)
