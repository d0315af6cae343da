"""The training callbacks: the evaluation that keeps the best model with its VecNormalize
statistics and writes the curve, defined on first use (SB3 is imported only when training)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from biped_env.util.atomic import atomic_path

from .records import write_curve_row

def _callbacks():
    """The callback classes (defined lazily: SB3 is imported only when training)."""
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class SaveVecNormalize(BaseCallback):
        """On a new best evaluation, save the VecNormalize statistics beside ``best_model.zip``."""

        def __init__(self, path: str):
            super().__init__()
            self.path = path

        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                with atomic_path(self.path) as tmp:
                    vn.save(str(tmp))
            return True

    class GaitEvalCallback(EvalCallback):
        """EvalCallback that also records how far each evaluation episode walked (x0, m) and
        writes the evaluation curve (``curve.csv``, ``curve.png``) after every evaluation.
        Evaluations before ``best_from`` env steps are recorded but do not compete for the
        best model (a reward whose terms are still ramping in scores policies that were
        trained for another one); those from the run's end on (``run_steps``, the run's
        length in env steps, and the final evaluation, :meth:`evaluate_now`) always
        compete, so every run has a best model."""

        def __init__(self, *a, curve_path: str, start_time: float, best_from: int = 0,
                     run_steps: int | None = None, **kw):
            super().__init__(*a, **kw)
            self.curve_path = curve_path
            self.start_time = start_time
            self.best_from = int(best_from)
            self.run_steps = np.inf if run_steps is None else int(run_steps)
            self._distances: list[float] = []
            self.best_timesteps: int | None = None  # env steps of the best evaluation so far
            self.last_row: dict[str, Any] | None = None  # the last evaluation's curve row

        def _log_success_callback(self, locals_, globals_):
            super()._log_success_callback(locals_, globals_)
            if locals_["done"]:
                self._distances.append(float(locals_["info"]["x_position"]))

        def _on_step(self) -> bool:
            due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if due:
                self._distances = []
                best_before = self.best_mean_reward
                # an evaluation that must not compete meets a best it cannot beat
                shut_out = self.num_timesteps < min(self.best_from, self.run_steps)
                if shut_out:
                    self.best_mean_reward = np.inf
            keep_going = super()._on_step()
            if due:
                if shut_out:
                    self.best_mean_reward = best_before
                elif self.best_mean_reward > best_before:
                    self.best_timesteps = self.num_timesteps
                lengths = self.evaluations_length[-1]
                self.last_row = row = {"timesteps": self.num_timesteps,
                       "mean_reward": float(np.mean(self.evaluations_results[-1])),
                       "std_reward": float(np.std(self.evaluations_results[-1])),
                       "mean_ep_length": float(np.mean(lengths)),
                       "min_ep_length": int(np.min(lengths)),
                       "mean_distance_m": float(np.mean(self._distances)) if self._distances else float("nan"),
                       "wall_s": round(time.time() - self.start_time, 1)}
                self.logger.record("eval/mean_distance_m", row["mean_distance_m"])
                write_curve_row(self.curve_path, row)
            return keep_going

        def evaluate_now(self) -> dict[str, Any]:
            """The run ends here: evaluate at the current step, as a scheduled evaluation
            does (curve row, best model, evaluations.npz), competing whatever ``best_from``
            says, unless the last evaluation was at this step and competed (one shut out,
            possible where ``run_steps`` was not given or the run stopped early, is done
            again, a second row at the step); returns the curve row of the evaluation at the
            current step."""
            self.run_steps = min(self.run_steps, self.num_timesteps)
            done = self.evaluations_timesteps[-1] if self.evaluations_timesteps else None
            if done != self.num_timesteps or self.best_timesteps is None:
                freq, self.eval_freq = self.eval_freq, 1  # due now
                try:
                    self._on_step()
                finally:
                    self.eval_freq = freq
            return self.last_row

    return SaveVecNormalize, GaitEvalCallback
