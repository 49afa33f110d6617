"""A trained diffusion policy steered at inference time by guidance costs, as a rollout `RobotPolicy`.

Per env step: the observation's robot position, nearest wall point and companion target's previous position
give the cost terms (`colson.guidance.costs.build_guidance`), each row's chain noise is drawn from that row's
own generator, and the guided reverse chain (`colson.nets.schedule.sample`, step S2) yields actions that are
mapped to velocities exactly as unguided ones. No weights change; several terms compose by adding their
weighted costs before the gradient.

How Algorithms 2 and 3 are read where they are misprinted or loose:

- x0_hat = x_T / sqrt(abar_tau) - ...: x_T is a slip for the current iterate x_tau (the network is evaluated at
  x_tau in the same line); x_tau is used.
- x_{tau-1} ~ N(mu_tau, sigma_tau I): sigma_tau is defined as the square root of the posterior variance, i.e. a
  standard deviation, so the covariance is sigma_tau^2 I: x_{tau-1} = mu_tau + sigma_tau z, z ~ N(0, I).
- The sign of Psi: Algorithm 1 regresses Psi onto +alpha grad_a Q, but Algorithms 2 and 3 use Psi as a noise
  prediction, x0_hat = (x_tau - sqrt(1 - abar) Psi) / sqrt(abar), which climbs Q only if Psi points along
  -grad_a Q. The project regresses eps_theta onto -alpha grad_a Q (the official QSM convention, see
  `colson.algos.qsm`), so x0_hat = (x - sqrt(1 - abar) eps) / sqrt(abar) climbs Q and guidance subtracts the
  cost gradient from it.
- Algorithm 3's posterior mean mu_tau uses x_0 where the guided x0_hat is meant (x_0 does not exist yet inside
  the loop; Algorithm 2 writes x0_hat in the same line); x0_hat is used.
- Algorithm 3's J_c prints p^i_t; its input and text give p^i_{t-1}, which is used (see `costs`).
- grad_{x_tau} J(x0_hat) is the full derivative through the noise network, not only d x0_hat / d x_tau =
  1 / sqrt(abar); the sampler backpropagates through eps_theta.
- Weights: the paper guides with weight 1; each term here carries a weight w >= 0 (J <- sum w J).
- Actions are in [-1, 1]^2, not m/s: the costs see the velocity that would be executed, by the policy's
  kinematics: v = action_to_velocity(x0_hat) (holonomic), or a unicycle's speed and heading change turned into
  its world velocity from the robot's heading (`colson.guidance.costs.ActionMap`).
- The last step (tau = 1) has sigma_1 = 0, which read literally leaves it unguided; it is guided with sigma_2,
  the clipped posterior std of the DDPM reference code (see `colson.nets.schedule`, sigma^g). Under QSM that last
  network step alone pulls the action back to the critic's maximum and undid the guidance of all earlier steps.

Beyond the paper, a guided policy may draw `samples` guided chains per robot and execute the one whose action
has the lowest weighted cost sum_j w_j J_j (ties to the first chain). The gradient step cannot slow a robot whose
x0_hat lies outside the unit disc, where the clip of Eq. (0) of `costs` passes only the gradient's tangential
part; ranking whole chains by the cost itself needs no gradient (docs/DESIGN.md, "Best of N guided chains").
samples = 1 (the default) is the paper's sampler.

Evaluation samples the chain without the training-time exploration noise (`DiffusionPolicy.act`'s
deterministic=True); the chain's own noise stays, drawn per row.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from colson.guidance import GUIDED_SAMPLERS, Term, check_samples, parse_guidance
from colson.guidance.costs import build_guidance, weighted_cost
from colson.nets.schedule import row_noise


GUIDED_MIN_ROWS = 8
"""The torch guided sampler runs on at least this many rows, short batches padded with copies of row 0: its
matmul kernels for 1-3 rows round differently from its larger-batch ones. (The compiled sampler's rows are
exact in any batch and need no padding.)"""


def pad_rows(obs, noise: torch.Tensor):
    """(obs, noise) padded to GUIDED_MIN_ROWS rows with copies of row 0; unchanged if already that long."""
    b = obs.batch_size
    if b >= GUIDED_MIN_ROWS:
        return obs, noise
    rows = np.concatenate([np.arange(b), np.zeros(GUIDED_MIN_ROWS - b, dtype=np.int64)])
    return obs[rows], noise[:, torch.as_tensor(rows)]


class GuidedDiffusionRobot:
    """`colson.eval.rollouts.RobotPolicy` over a `colson.policy.DiffusionPolicy`, with optional guidance.

    Args:
        policy: the trained policy (its actor, v_pref and noise_scale are used; its own generator is not).
        terms: `Term`s (`colson.guidance.parse_guidance`) or (name, weight) pairs, name in COSTS, weight >= 0,
            parsed here once; empty or all-zero weights sample exactly the unguided actions under the same
            noise.
        name: label for reports (default: the policy's).
        sampler: one of GUIDED_SAMPLERS, passed on as the policy's row_exact (True for "compiled"), from which
            `colson.nets.schedule.runs_compiled` picks the chain. "compiled" (`colson.guidance.kernel`) computes
            each row on its own, so a case plays the same whatever its batch or worker, and takes under a
            fortieth of the torch sampler's time for one robot; "torch" differentiates with autograd, on at
            least GUIDED_MIN_ROWS rows. The two agree to float32 rounding, which guided rollouts amplify into
            other episodes.
        samples: guided chains per robot, the one of lowest weighted guidance cost executed (module
            docstring); 1 is the paper's sampler. Without a positive weight there is nothing to rank by and one
            chain is drawn, so all-zero weights still give exactly the unguided actions.
    """

    def __init__(self, policy, terms: Sequence[Term | tuple[str, float]] = (), name: str | None = None,
                 sampler: str = "compiled", samples: int = 1):
        if sampler not in GUIDED_SAMPLERS:
            raise ValueError(f"guided sampler must be one of {', '.join(GUIDED_SAMPLERS)}; got {sampler!r}")
        check_samples(samples)
        self.samples = samples
        self.policy = policy
        self.terms = parse_guidance(terms, weights={})
        self.name = name or getattr(policy, "name", "diffusion")
        self.sampler = sampler

    def act(self, obs, state, crowd, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        """World-frame velocities for a batch.

        Args:
            obs: `colson.sim.state.Observation` (B rows).
            state: the simulator state (unused: everything guidance needs is in `obs`).
            crowd: the `colson.sim.crowd.Crowd`; its params give dt and the robot radius.
            rngs: one generator per row, seeded per test case.

        Returns:
            (B, 2) float64 commands of the policy's kinematics (`colson.algos.common.action_to_command`):
            velocities (m/s), |v| <= the policy's v_pref, or a unicycle's (speed m/s, heading change rad).
        """
        b = obs.batch_size
        if len(rngs) != b:
            raise ValueError(f"need one generator per row: {b} rows, {len(rngs)} generators")
        steps, dim = self.policy.actor.schedule.num_steps, self.policy.actor.action_dim
        if not any(weight > 0 for _, weight in self.terms):  # build_guidance would drop every term
            return self.policy.act(obs, noise=row_noise(rngs, steps, dim, getattr(self.policy, "samples", 1)))
        n = self.samples
        noise = row_noise(rngs, steps, dim, n)  # row b n + j: robot b's j-th chain
        if n > 1:
            obs = obs[np.repeat(np.arange(b), n)]
        if self.sampler == "torch":
            obs, noise = pad_rows(obs, noise)
        sim = self._sim(crowd)
        guidance = build_guidance(self.terms, obs, crowd.params, v_pref=self.policy.v_pref,
                                  kinematics=sim.kinematics, max_rotation=sim.max_rotation)
        # row-exact: the compiled guided chain; else torch's (colson.nets.schedule.runs_compiled)
        v = self.policy.act(obs, guidance=guidance, noise=noise, row_exact=self.sampler == "compiled")
        if n == 1:
            return v[:b]
        cost = weighted_cost(guidance, self._action(v, sim))[:b * n].reshape(b, n)
        return v[:b * n].reshape(b, n, -1)[np.arange(b), cost.argmin(axis=1)]

    def _sim(self, crowd):
        """The sim parameters the policy maps its actions by (its training config's), else the simulator's."""
        config = getattr(self.policy, "config", None)
        return getattr(config, "sim", None) or crowd.params

    def _action(self, v: np.ndarray, sim) -> np.ndarray:
        """The (box-clipped) actions behind the policy's commands v, float64, for ranking chains by cost."""
        if sim.kinematics == "holonomic":
            return v / self.policy.v_pref
        return np.stack([2.0 * v[:, 0] / self.policy.v_pref - 1.0, v[:, 1] / sim.max_rotation], -1)
