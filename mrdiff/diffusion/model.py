"""Trajectory diffusion: normaliser, denoising loss with inpainting, DDPM/DDIM samplers.

A trajectory is [horizon, state] with state = `columns` of the trajectory table (default
x, y, vx, vy). The condition c = (start, goal) positions is given to the network and
inpainted: the start state (position, at rest) at t = 0 and the goal position at t = H-1
are written into the sample before the first step and after every step (Algorithm 1).

With `knots = K` the network denoises the K control points of a clamped cubic B-spline in
time instead (`mrdiff.diffusion.spline`): x_t is [K, 2] (positions), its first and last
control points are inpainted, and `states(x)` evaluates the H states the plan, the guides
and the metrics see.

Training (the table as arrays, the optimiser step, the epochs) is `mrdiff.diffusion.training`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
import torch

from mrdiff.bounds import Count, NonNegative, NonNegativeInt, OpenShare, Positive
from mrdiff.diffusion.schedule import NoiseSchedule, ScheduleKind
from mrdiff.diffusion.spline import acceleration_smoother, bspline_basis, greville_abscissae
from mrdiff.diffusion.unet import TemporalUnet, check_horizon

__all__ = [
    "DiffusionConfig",
    "TrajectoryDiffusion",
    "Guide",
    "from_checkpoint",
]

Prediction = Literal["epsilon", "sample", "v"]
Guide = Callable[[torch.Tensor, int], torch.Tensor]
"""guide(x, t) -> lambda * grad log-value w.r.t. x (normalised space), shaped like x. x is
x_t, or the predicted clean plan when the guide's `space` attribute is "clean"."""


def _with_grad(guide: Guide, x: torch.Tensor, t: int) -> torch.Tensor:
    with torch.enable_grad():
        return guide(x, t)


_VELOCITY = ("vx", "vy")


def _same_weights(old: tuple, new: tuple) -> bool:
    """Whether two (module, [(tensor, version, data_ptr)]) records name the same module with
    the same tensors, unchanged (held, not by id: a freed module's id can be reused)."""
    (old_module, old_weights), (new_module, new_weights) = old, new
    return (
        old_module is new_module
        and len(old_weights) == len(new_weights)
        and all(
            a[0] is b[0] and a[1:] == b[1:] for a, b in zip(old_weights, new_weights, strict=True)
        )
    )


@dataclass(frozen=True)
class DiffusionConfig:
    """The diffusion_checkpoint stage; defaults are the paper profile."""

    n_steps: Count = 256
    """Denoising steps T (the paper's 256)."""
    schedule: ScheduleKind = "cosine"
    """Noise schedule of the forward process."""
    prediction: Prediction = "sample"
    """What the network predicts: the noise ("epsilon", the paper's L_traj-gen), the clean
    trajectory ("sample", as Diffuser's maze2d models do) or v = sqrt(abar) eps -
    sqrt(1 - abar) tau_0 ("v", Salimans and Ho 2022: like "sample" when noisy, like
    "epsilon" when nearly clean: smoother plans, more wall contact); docs/decisions.md,
    "Diffusion"."""
    columns: tuple[str, ...] | None = None
    """Trajectory-table columns the model generates; x and y must come first. None: x, y
    when knots > 0 (a spline of positions), else x, y, vx, vy."""
    knots: NonNegativeInt = 32
    """0: the network generates all H states. K > 0: it generates K control points of a
    clamped cubic B-spline evaluated at the H states (positions only: columns must be
    x, y; K must divide by 2^(levels - 1)); docs/decisions.md, "Diffusion"."""
    end_weight: Positive = 10.0
    """Loss weight of the generated rows next to the inpainted start and goal, where a
    network's error shows as a jump (1: every row alike)."""
    arrive_at_rest: bool = False
    """With knots: inpaint the goal into the last two control points as well, so that the
    spline arrives at rest (its last step shrinks to nothing instead of jumping)."""
    line_residual: bool = False
    """With knots and "sample": the network predicts the clean plan's offset from the
    constant-speed straight line from start to goal instead of the plan itself. Short plans
    then keep an even speed (no jumps), but plans cut more corners, so it is off;
    docs/decisions.md, "Diffusion"."""
    smoothing: NonNegative = 300.0
    """Tau of an acceleration prior on every clean plan the network predicts. Each
    reverse step replaces the prediction p by argmin_q ||q - p||^2 + tau ||accelerations||^2
    (the states' second differences, in steps; the inpainted ends fixed; one fixed linear map),
    so a timing error the network makes is spread over the plan instead of showing as a jump
    beside the goal. The first term runs over the rows the network denoises (32 control points
    with knots, else the 176 states), so a tau is not the same strength in both. Sampling
    only: the training is the same. 0: off. 300 is chosen with knots = 32 on held-out pairs
    other than the check's (docs/decisions.md, "Diffusion")."""
    dim: Count = 32
    """Channels of the U-Net's first level (docs/decisions.md, "Diffusion")."""
    dim_mults: tuple[Count, ...] = (1, 2, 4)
    """Channel multipliers per level; the horizon must divide by 2^(levels - 1)."""
    kernel: Count = 5
    """Temporal convolution width of the U-Net's blocks."""
    epochs: Count = 100
    """Passes over the data set (the paper's 40; docs/decisions.md, "Diffusion")."""
    batch_size: Count = 32
    """Trajectories per step."""
    learning_rate: Positive = 1e-3
    """Adam learning rate."""
    ema_decay: OpenShare = 0.99
    """Decay of the weight average used for sampling."""
    clip_x0: Positive | None = 1.0
    """Clip the predicted clean trajectory to this range in normalised units (None: off)."""
    seed: NonNegativeInt = 0
    """Seed of initialisation and batches."""
    torch_threads: Count = 2
    """Threads for torch during training."""

    def __post_init__(self) -> None:
        if self.columns is None:
            columns = ("x", "y") if self.knots else ("x", "y", "vx", "vy")
        else:
            columns = tuple(self.columns)
        object.__setattr__(self, "columns", columns)
        if self.prediction not in ("epsilon", "sample", "v"):
            raise ValueError(
                f"prediction must be 'epsilon', 'sample' or 'v', got {self.prediction!r}"
            )
        if self.schedule not in ("linear", "cosine"):
            raise ValueError(f"schedule must be 'linear' or 'cosine', got {self.schedule!r}")
        if tuple(self.columns[:2]) != ("x", "y"):
            raise ValueError(f"columns must start with 'x', 'y', got {self.columns}")
        for name in ("n_steps", "dim", "epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.end_weight <= 0:
            raise ValueError(f"end_weight must be positive, got {self.end_weight}")
        if not 0 <= self.ema_decay < 1:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if self.knots < 0 or 0 < self.knots < 4:
            raise ValueError(f"knots must be 0 (off) or >= 4 (a cubic spline), got {self.knots}")
        if self.line_residual and not (self.knots and self.prediction == "sample"):
            raise ValueError(
                "line_residual needs a spline (knots > 0) and prediction 'sample', got "
                f"knots = {self.knots}, prediction = {self.prediction!r}"
            )
        if self.smoothing < 0:
            raise ValueError(f"smoothing must be >= 0, got {self.smoothing}")
        if self.knots and self.columns != ("x", "y"):
            raise ValueError(
                f"knots = {self.knots} generates positions only: columns must be ('x', 'y'), "
                f"got {self.columns}"
            )

    @property
    def start_rows(self) -> int:
        """Rows the start is inpainted into: a spline starts at rest when its first two
        control points coincide."""
        return 2 if self.knots else 1

    @property
    def goal_rows(self) -> int:
        """Rows the goal is inpainted into (two when a spline arrives at rest)."""
        return 2 if self.knots and self.arrive_at_rest else 1


class TrajectoryDiffusion:
    """A trained (or training) epsilon-model with its schedule and min-max normaliser.

    `horizon` is H, the states of a plan; `length` the rows the network denoises: H, or the
    spline's K control points."""

    def __init__(
        self, config: DiffusionConfig, horizon: int, low: torch.Tensor, high: torch.Tensor
    ):
        self.length = config.knots or horizon
        check_horizon(self.length, config.dim_mults)
        self.basis = bspline_basis(config.knots, horizon) if config.knots else None
        self.rest_rows, self.goal_rows = config.start_rows, config.goal_rows
        self.line_times = greville_abscissae(config.knots) if config.knots else None
        self.smoother = (  # over the positions: the spline's, or the H states' (knots = 0)
            acceleration_smoother(
                self.basis if config.knots else torch.eye(horizon),
                config.smoothing,
                start_points=self.rest_rows,
                goal_points=self.goal_rows,
            )
            if config.smoothing
            else None
        )
        self.config, self.horizon = config, horizon
        self.state_dim = len(config.columns)
        self.low, self.high = low.float(), high.float()
        self.schedule = NoiseSchedule(config.n_steps, config.schedule)
        self.model = TemporalUnet(
            horizon=self.length,
            state_dim=self.state_dim,
            cond_dim=4,
            dim=config.dim,
            dim_mults=config.dim_mults,
            kernel=config.kernel,
        )
        self._velocity = [i for i, c in enumerate(config.columns) if c in _VELOCITY]
        self._frozen: tuple[tuple, torch.jit.ScriptModule] | None = None  # (weights, network)

    def sampling_network(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor):
        """The U-Net traced and frozen by TorchScript, for calls without gradient: the same
        ops, outputs equal to the module's to the bit (tested at 1-40 rows), without Python's
        per-module dispatch (`benchmarks.performance.sampling_call` times it). Rebuilt when
        the module, a weight tensor or its version counter changes (an optimiser step,
        load_state_dict, `.to`); a change made through `.data` bypasses the counter and is
        not seen. A forward replaced on the instance (a stub) is called as it is."""
        if "forward" in vars(self.model):
            return self.model
        weights = [
            (tensor, tensor._version, tensor.data_ptr())
            for tensor in (*self.model.parameters(), *self.model.buffers())
        ]
        if self._frozen is None or not _same_weights(self._frozen[0], (self.model, weights)):
            training = self.model.training
            with warnings.catch_warnings():
                # The trace drops forward's shape check: predict_noise checks x first.
                # TorchScript is deprecated in torch 2.13 (pinned); torch.compile is not
                # equal to the bit and compiles per batch size (docs/decisions.md, "Sampling").
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                warnings.simplefilter("ignore", DeprecationWarning)
                traced = torch.jit.trace(self.model.eval(), (x, t, cond), check_trace=False)
                self._frozen = (self.model, weights), torch.jit.freeze(traced)
            self.model.train(training)
        return self._frozen[1]

    # --- normalisation and conditioning ----------------------------------------------

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        """Physical [..., state] -> [-1, 1] per dimension."""
        return 2 * (x - self.low) / (self.high - self.low) - 1

    def unnormalise(self, x: torch.Tensor) -> torch.Tensor:
        return (x + 1) / 2 * (self.high - self.low) + self.low

    def states(self, x: torch.Tensor) -> torch.Tensor:
        """Physical states [B, H, state] of normalised samples x [B, length, state]
        (differentiable: the guides take their gradients through it)."""
        physical = self.unnormalise(x)
        return physical if self.basis is None else self.basis @ physical

    def condition(self, starts: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """Normalised c = (start, goal) [B, 4] from positions [B, 2] each."""
        lo, hi = self.low[:2], self.high[:2]
        scale = lambda p: 2 * (p - lo) / (hi - lo) - 1  # noqa: E731
        return torch.cat([scale(starts), scale(goals)], dim=-1)

    def inpaint(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Write start (position, zero velocity) at t = 0 and goal position at t = H-1.

        A spline starts at rest when its first two control points coincide, so both are the
        start there (the data's first step is ~1 cm: the car starts from rest)."""
        x = x.clone()
        x[:, : self.rest_rows, :2] = cond[:, None, :2]
        x[:, -self.goal_rows :, :2] = cond[:, None, 2:]
        zero_velocity = self.normalise(torch.zeros(self.state_dim))[self._velocity]
        x[:, 0, self._velocity] = zero_velocity
        return x

    def line(self, cond: torch.Tensor) -> torch.Tensor:
        """[B, K, 2] normalised control points of the constant-speed line from start to goal."""
        start, goal = cond[:, None, :2], cond[:, None, 2:]
        return start + self.line_times[None, :, None] * (goal - start)

    def _sample_from_output(self, out: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """The network's predicted clean plan (with line_residual: the line plus its output)."""
        return out + self.line(cond) if self.config.line_residual else out

    def _free_mask(self) -> torch.Tensor:
        """1 where the model generates, 0 where inpainting fixes the value [H, state]."""
        mask = torch.ones(self.length, self.state_dim)
        mask[: self.rest_rows, :2] = mask[-self.goal_rows :, :2] = 0
        mask[0, self._velocity] = 0
        if self.config.end_weight != 1.0:  # the free rows next to the inpainted ends
            mask[self.rest_rows] *= self.config.end_weight
            mask[-1 - self.goal_rows] *= self.config.end_weight
        return mask

    # --- training ----------------------------------------------------------------------

    def loss(
        self, x0: torch.Tensor, cond: torch.Tensor, generator=None, t: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(L_traj-gen) || eps - eps_theta(tau_t, t, c) ||^2 over the generated entries (or the
        same error of the sample or of v, whichever the network predicts); t [B] is drawn
        uniformly unless given."""
        if t is None:
            t = torch.randint(0, self.config.n_steps, (x0.shape[0],), generator=generator)
        noise = torch.randn(x0.shape, generator=generator)
        x_t = self.inpaint(self.schedule.q_sample(x0, t, noise), cond)
        mask = self._free_mask()
        if self.config.prediction == "epsilon":
            target = noise
        elif self.config.prediction == "sample":
            target = x0 if not self.config.line_residual else x0 - self.line(cond)
        else:
            target = self.schedule.v_target(x0, t, noise)
        error = (self.model(x_t, t, cond) - target).square() * mask
        return error.sum() / ((mask > 0).sum() * x0.shape[0])

    # --- sampling ----------------------------------------------------------------------

    @torch.no_grad()
    def sample(
        self,
        starts: torch.Tensor,
        goals: torch.Tensor,
        *,
        seed: int | None = None,
        initial_noise: torch.Tensor | None = None,
        guide: Guide | None = None,
        method: Literal["ddpm", "ddim"] = "ddpm",
        ddim_steps: int = 32,
        step_noise: torch.Tensor | None = None,
        steps: int | None = None,
    ) -> torch.Tensor:
        """Trajectories [B, H, state] (physical units) from start/goal positions [B, 2].

        initial_noise [B, H, state] fixes tau_T (e.g. the same for every method of a
        paired comparison); otherwise it is drawn from `seed`. step_noise [T, B, H, state]
        fixes the DDPM noise of each step, from t = T-1 down (a row's noise then does not
        depend on how many rows share the batch); otherwise it is drawn from `seed`. A
        guide adds Sigma_t * guide(tau_t, t) to each DDPM mean. steps: DDPM on that many
        of the T steps, evenly spaced (`sampling_times`; None: all T); the unguided DDIM
        sampler takes ddim_steps instead.
        """
        starts, goals = torch.as_tensor(starts).float(), torch.as_tensor(goals).float()
        generator = torch.Generator().manual_seed(seed if seed is not None else 0)
        shape = (len(starts), self.length, self.state_dim)
        if initial_noise is None:
            initial_noise = torch.randn(shape, generator=generator)
        elif tuple(initial_noise.shape) != shape:
            raise ValueError(f"initial_noise must be {shape}, got {tuple(initial_noise.shape)}")
        cond = self.condition(starts, goals)
        x = self.inpaint(initial_noise, cond)
        self.model.eval()
        if step_noise is not None and tuple(step_noise.shape) != (self.config.n_steps, *shape):
            raise ValueError(
                f"step_noise must be {(self.config.n_steps, *shape)}, got {tuple(step_noise.shape)}"
            )
        if method == "ddpm":
            x = self._ddpm(x, cond, generator, guide, step_noise, steps)
        elif method == "ddim":
            if guide is not None or steps is not None:
                raise ValueError(
                    f"the DDIM sampler takes no guide and counts its steps in ddim_steps, got "
                    f"guide={guide!r}, steps={steps!r}; for a guided sampler on fewer steps "
                    "use method 'ddpm' with steps"
                )
            x = self._ddim(x, cond, ddim_steps)
        else:
            raise ValueError(f"unknown method {method!r}; accepted: 'ddpm', 'ddim'")
        return self.finish(x, starts, goals)

    def finish(self, x: torch.Tensor, starts: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """Physical states [B, H, state] of a finished normalised sample x, with the
        inpainted values exact in physical units, not only up to float rounding."""
        out = self.states(x)
        out[:, 0, :2], out[:, -1, :2] = starts, goals
        out[:, 0, self._velocity] = 0.0
        return out

    def predict_noise(
        self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor, network=None
    ) -> torch.Tensor:
        """eps_theta(x_t, t, c), derived from the network's sample or v when it predicts those;
        with `smoothing`, the noise of the smoothed clean plan. network: the U-Net to call (a
        sampler passes `sampling_network`, looked up once per sample: the lookup walks every
        weight, ~0.4 ms); None: the module under a gradient, else `sampling_network`."""
        if network is None:
            grad = torch.is_grad_enabled()
            network = self.model if grad else self.sampling_network(x, t, cond)
        self.model.check_input(x)
        out = network(x, t, cond)
        if self.config.prediction == "sample":
            x0 = self._sample_from_output(out, cond)
            if self.smoother is None:
                return self.schedule.noise_from_x0(x, t, x0)
        else:
            v_prediction = self.config.prediction == "v"
            eps = self.schedule.noise_from_v(x, t, out) if v_prediction else out
            if self.smoother is None:
                return eps
            x0 = self.schedule.predict_x0(x, t, eps)
        # The fixed rows the smoothing keeps are the inpainted ends, not the network's (unused)
        # output there.
        x0 = self.inpaint(x0, cond)
        x0[..., :2] = self.smoother @ x0[..., :2]
        return self.schedule.noise_from_x0(x, t, x0)

    def sampling_times(self, steps: int | None = None) -> np.ndarray:
        """The diffusion times a DDPM sampler of `steps` steps visits, from T - 1 down to 0,
        evenly spaced (None: all T)."""
        total = self.config.n_steps
        if steps is None:
            return np.arange(total)[::-1]
        whole = isinstance(steps, int | np.integer) and not isinstance(steps, bool)
        if not whole or not 1 <= steps <= total:
            raise ValueError(
                f"sampling steps must be an int in [1, {total}] (the model's n_steps), got "
                f"{steps!r}"
            )
        # From T - 1 (pure noise) down; one step is a single prediction from there.
        return np.unique(np.linspace(total - 1, 0, steps).round().astype(int))[::-1]

    def sampling_plan(self, steps: int | None = None) -> tuple[NoiseSchedule, list[tuple]]:
        """The schedule a DDPM sampler of `steps` steps takes (the model's own for all T, else
        respaced to its times, `NoiseSchedule.respaced`) and its steps, first to last: (t, the
        step's index in that schedule, the row of step_noise it reads: T - 1 - t, the noise of
        time t whatever steps visit it)."""
        times, last = self.sampling_times(steps), self.config.n_steps - 1
        full = len(times) == self.config.n_steps
        schedule = self.schedule if full else self.schedule.respaced(times[::-1])
        return schedule, [(int(t), len(times) - 1 - k, last - int(t)) for k, t in enumerate(times)]

    def _ddpm(self, x, cond, generator, guide: Guide | None, step_noise=None, steps=None):
        schedule, visits = self.sampling_plan(steps)
        network = self.sampling_network(x, torch.zeros(len(x), dtype=torch.long), cond)
        return self.denoise(x, cond, visits, schedule, network, guide, step_noise, generator)

    @torch.no_grad()
    def denoise(
        self,
        x: torch.Tensor,
        cond: torch.Tensor,
        visits: list[tuple],
        schedule: NoiseSchedule,
        network,
        guide: Guide | None = None,
        step_noise: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """The sampler loop: `reverse_step` at each of `visits` (`sampling_plan`'s, all or a
        run of them) in turn, from normalised x [B, length, state]. Each step's noise is
        step_noise's row of that step when given ([T, B, ...]), else drawn from `generator`."""
        for t, index, row in visits:
            drawn = step_noise is None
            noise = torch.randn(x.shape, generator=generator) if drawn else step_noise[row]
            x = self.reverse_step(x, t, cond, noise, guide, schedule, index, network)
        return x

    @torch.no_grad()
    def reverse_step(
        self,
        x: torch.Tensor,
        t: int,
        cond: torch.Tensor,
        noise: torch.Tensor,
        guide: Guide | None = None,
        schedule: NoiseSchedule | None = None,
        index: int | None = None,
        network=None,
    ) -> torch.Tensor:
        """Algorithm 1's inner step on normalised x_t [B, H, state]: the (guided) mean
        mu + Sigma_t guide(x_t, t) plus sqrt(Sigma_t) noise, then start and goal re-inpainted.
        A guide whose `space` is "clean" shifts the predicted clean plan instead. With a
        respaced `schedule` (`sampling_plan`), the step is its step `index`; the network
        and the guide see t. network: as `predict_noise` takes it."""
        if (schedule is None) != (index is None):
            raise ValueError(
                f"a respaced schedule needs its step index and an index its schedule; got "
                f"schedule {'None' if schedule is None else 'given'}, index {index!r}"
            )
        tt = torch.full((len(x),), t, dtype=torch.long)
        eps = self.predict_noise(x, tt, cond, network)
        gradient, x0_guide = None, None
        if guide is not None and getattr(guide, "space", "noisy") == "clean":

            def x0_guide(x0: torch.Tensor) -> torch.Tensor:
                # The guide sees the predicted clean plan, ends inpainted as in the final plan.
                return _with_grad(guide, self.inpaint(x0, cond), t)

        elif guide is not None:
            gradient = _with_grad(guide, x, t)
        schedule, index = (self.schedule, t) if schedule is None else (schedule, index)
        step = schedule.step(
            eps,
            index,
            x,
            noise=noise,
            guide_gradient=gradient,
            clip_x0=self.config.clip_x0,
            x0_guide=x0_guide,
        )
        return self.inpaint(step.prev_sample, cond)

    def _ddim(self, x, cond, n: int):
        """Deterministic DDIM (eta = 0) on n evenly spaced steps."""
        if not 1 <= n <= self.config.n_steps:
            raise ValueError(f"ddim_steps must be in [1, {self.config.n_steps}], got {n}")
        times = np.linspace(self.config.n_steps - 1, 0, n).round().astype(int)
        abar = self.schedule.alphas_cumprod
        for i, t in enumerate(times):
            tt = torch.full((len(x),), int(t), dtype=torch.long)
            eps = self.predict_noise(x, tt, cond)
            x0 = self.schedule.predict_x0(x, tt, eps)
            if self.config.clip_x0 is not None:
                x0 = x0.clamp(-self.config.clip_x0, self.config.clip_x0)
                eps = (x - abar[t].sqrt() * x0) / (1 - abar[t]).sqrt()
            prev = abar[times[i + 1]] if i + 1 < len(times) else torch.tensor(1.0)
            x = self.inpaint(prev.sqrt() * x0 + (1 - prev).sqrt() * eps, cond)
        return x

    # --- storage -----------------------------------------------------------------------

    def checkpoint(self) -> dict:
        """weights_only-loadable dict: weights, config, horizon, normaliser."""
        return {
            "state_dict": self.model.state_dict(),
            "config": asdict(self.config),
            "horizon": self.horizon,
            "low": self.low,
            "high": self.high,
        }


def from_checkpoint(stored: dict, *, horizon: int | None = None, state_dim: int | None = None):
    """Rebuild a TrajectoryDiffusion; horizon/state_dim, when given, must match the model."""
    raw = dict(stored["config"])
    raw["columns"], raw["dim_mults"] = tuple(raw["columns"]), tuple(raw["dim_mults"])
    raw.setdefault("knots", 0)  # checkpoints from before the spline option
    raw.setdefault("smoothing", 0.0)  # ... and from before the smoothing, sampled without it
    config = DiffusionConfig(**raw)
    if horizon is not None and horizon != stored["horizon"]:
        raise ValueError(
            f"the checkpoint generates horizon {stored['horizon']}, but horizon {horizon} "
            "was asked for; retrain diffusion_checkpoint on trajectories of that horizon"
        )
    if state_dim is not None and state_dim != len(config.columns):
        raise ValueError(
            f"the checkpoint generates {len(config.columns)} state dims {config.columns}, "
            f"but {state_dim} were asked for"
        )
    model = TrajectoryDiffusion(config, stored["horizon"], stored["low"], stored["high"])
    model.model.load_state_dict(stored["state_dict"])
    model.model.eval()
    return model
