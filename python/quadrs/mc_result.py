"""The result of a Monte Carlo study (:class:`MonteCarloResult`): its summary, its plot and its
file format (``.npz``, no pickles)."""

from __future__ import annotations

import dataclasses
import json
from typing import Any, Dict, Optional

import numpy as np

__all__ = ["MonteCarloResult"]


@dataclasses.dataclass
class MonteCarloResult:
    """The result of :meth:`MonteCarlo.run`.

    Attributes
    ----------
    config : dict — the study (so that :meth:`MonteCarlo.from_result` re-runs it).
    t : (T+1,) — times.
    mean, std, min, max : (T+1, 12) — over the runs still flying at each step (std: ddof = 0).
    count : (T+1,) — runs still flying (not diverged) at each step.
    final : (N, 12) or None — final states (a stopped run: its frozen state).
    trajectories : (keep, T+1, 12) — the first ``keep`` runs in full.
    samples : dict — per-run values used: mass (N,), inertia (N, 3), arm, yaw_coeff,
        max_rotor_force (inf: none), x0 (N, 12).
    status : (N,) str — "ok", "diverged", "singular", "nonfinite"; status_step (N,) — when.
    saturated_steps : (N,) — steps with a rotor clipped; max_tilt (N,) — largest |φ|, |θ|.
    metrics : dict — settled fraction, diverged counts, max tilt, saturation fraction, …
    """

    config: Dict[str, Any]
    t: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray
    count: np.ndarray
    final: Optional[np.ndarray]
    trajectories: np.ndarray
    samples: Dict[str, np.ndarray]
    status: Optional[np.ndarray]
    status_step: Optional[np.ndarray]
    saturated_steps: Optional[np.ndarray]
    max_tilt: Optional[np.ndarray]
    metrics: Dict[str, Any]

    def summary(self) -> str:
        """A readable table of the study and its metrics."""
        c, m = self.config, self.metrics
        d = c["dispersion"]
        lines = [
            f"quadrs Monte Carlo: {m['runs']:,} runs x {m['steps']:,} steps (dt = {c['dt']:g} s, "
            f"{m['steps'] * c['dt']:g} s), {c['plant']} plant, seed {c['seed']}",
            f"  dispersion ({d['kind']}): mass {d['mass']:g}, inertia {d['inertia']:g}, arm {d['arm']:g}, "
            f"yaw_coeff {d['yaw_coeff']:g}, max_rotor_force {d['max_rotor_force']:g}",
            "",
            f"  {'metric':<34}{'value':>14}",
            f"  {'settled (|e_pos| < 0.1 m, still)':<34}{m['settled_fraction'] * 100:>13.2f}%",
            f"  {'diverged (left the envelope)':<34}{m['diverged']:>14,}",
            f"  {'singular / non-finite':<34}{m['singular']:>7,} / {m['nonfinite']:<5,}",
            f"  {'max tilt over all runs [rad]':<34}{m['max_tilt']:>14.4f}",
            f"  {'runs with rotor saturation':<34}{m['saturated_runs']:>14,}",
            f"  {'saturated run-steps':<34}{m['saturation_fraction'] * 100:>13.3f}%",
            f"  {'final position RMS error [m]':<34}{m['final_position_rms']:>14.4g}",
            f"  {'worst final position error [m]':<34}{m['final_position_error_max']:>14.4g}",
            "",
            f"  {'state':<10}{'final mean':>13}{'final std':>13}{'min':>13}{'max':>13}",
        ]
        names = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")
        for j, nm in enumerate(names):
            lines.append(f"  {nm:<10}{self.mean[-1, j]:>13.4g}{self.std[-1, j]:>13.4g}{self.min[-1, j]:>13.4g}"
                         f"{self.max[-1, j]:>13.4g}")
        return "\n".join(lines)

    # -- files ------------------------------------------------------------------------------

    def save(self, path: Any) -> None:
        """Write an ``.npz`` (no pickles) with every array, the configuration and the version."""
        from . import __version__

        arrays = dict(t=self.t, mean=self.mean, std=self.std, min=self.min, max=self.max, count=self.count,
                      trajectories=self.trajectories)
        for k in ("final", "status_step", "saturated_steps", "max_tilt"):
            v = getattr(self, k)
            if v is not None:
                arrays[k] = v
        if self.status is not None:
            arrays["status"] = self.status.astype("U9")
        for k, v in self.samples.items():
            arrays[f"samples__{k}"] = v
        meta = dict(config=self.config, metrics=self.metrics, quadrs_version=__version__, format=1)
        arrays["meta"] = np.array(json.dumps(meta))
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: Any) -> "MonteCarloResult":
        """Read a file written by :meth:`save` (``allow_pickle=False``: a file cannot run code)."""
        with np.load(path, allow_pickle=False) as z:
            if "meta" not in z.files:
                raise ValueError(f"path: {path} is not a quadrs Monte Carlo result (no 'meta')")
            meta = json.loads(str(z["meta"]))
            get = lambda k: z[k] if k in z.files else None  # noqa: E731
            samples = {k[len("samples__"):]: z[k] for k in z.files if k.startswith("samples__")}
            return cls(
                config=meta["config"], t=z["t"], mean=z["mean"], std=z["std"], min=z["min"], max=z["max"],
                count=z["count"], final=get("final"), trajectories=z["trajectories"], samples=samples,
                status=get("status"), status_step=get("status_step"), saturated_steps=get("saturated_steps"),
                max_tilt=get("max_tilt"), metrics=meta["metrics"],
            )

    def plot(self, path: Any) -> Any:
        """Mean ± std bands and min/max envelopes of position and attitude, with the kept runs,
        written to ``path`` (PNG). Needs matplotlib."""
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("plot needs matplotlib: pip install 'quadrs[plot]'") from exc
        names = [("x", 0, "m"), ("y", 1, "m"), ("z (down)", 2, "m"), ("roll φ", 6, "rad"), ("pitch θ", 7, "rad"),
                 ("yaw ψ", 8, "rad")]
        fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
        for ax, (label, j, unit) in zip(axes.ravel(), names):
            ax.fill_between(self.t, self.min[:, j], self.max[:, j], color="tab:blue", alpha=0.12, label="min/max")
            ax.fill_between(self.t, self.mean[:, j] - self.std[:, j], self.mean[:, j] + self.std[:, j],
                            color="tab:blue", alpha=0.3, label="mean ± std")
            for tr in self.trajectories:
                ax.plot(self.t, tr[:, j], color="0.35", lw=0.5, alpha=0.6)
            ax.plot(self.t, self.mean[:, j], color="tab:blue", lw=1.5, label="mean")
            ax.set_title(label)
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        axes[0, 0].legend(loc="best", fontsize=8)
        m = self.metrics
        fig.suptitle(f"quadrs Monte Carlo: {m['runs']:,} runs, {self.config['plant']} plant; "
                     f"settled {m['settled_fraction'] * 100:.1f}%, diverged {m['diverged']}")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path
