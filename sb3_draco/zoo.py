"""rl-zoo3 with DRACO2: ``python -m sb3_draco.zoo train|enjoy [rl-zoo3 arguments]``.

rl-zoo3 fixes the choices of ``--algo`` when it parses its arguments, so ``python -m rl_zoo3.train`` cannot
know an algorithm of another package. This launcher adds ``draco2`` to rl-zoo3's registries (``ALGOS``, the
``-optimize`` samplers and converters), registers the ``sb3_draco/...`` ids, points ``--conf-file`` at the
shipped ``sb3_draco/hyperparams/draco2.yml`` unless one is given, and runs rl-zoo3's own ``train`` or ``enjoy``
with the rest of the arguments. With ``-optimize``, a trial's backoff threshold and history length (env
settings, see :func:`sb3_draco.tuning.space.env_kwargs_of`) are given to that trial's envs.

Needs the ``zoo`` extra: ``pip install 'sb3-draco[zoo]'``.
"""

from __future__ import annotations

import sys
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["HYPERPARAMS_FILE", "main", "register"]

#: The shipped rl-zoo3 hyperparameters of DRACO2.
HYPERPARAMS_FILE = "hyperparams/draco2.yml"
_ALGO = "draco2"


def register() -> None:
    """Add DRACO2 to rl-zoo3's algorithm, sampler and converter registries (idempotent)."""
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS

    import sb3_draco  # noqa: F401  (registers the gymnasium ids)
    from sb3_draco import DRACO2
    from sb3_draco.tuning.space import convert_draco2_params, sample_draco2_params

    ALGOS.setdefault(_ALGO, DRACO2)
    HYPERPARAMS_SAMPLER.setdefault(_ALGO, sample_draco2_params)
    HYPERPARAMS_CONVERTER.setdefault(_ALGO, convert_draco2_params)


def _experiment_manager() -> Any:
    from rl_zoo3.exp_manager import ExperimentManager

    from sb3_draco.tuning.space import ZOO_ENV_KWARGS

    class DracoExperimentManager(ExperimentManager):
        """rl-zoo3's manager; during an ``-optimize`` trial its envs get the trial's env settings."""

        _trial: Any = None
        env_kwargs: dict[str, Any]
        eval_env_kwargs: dict[str, Any]

        def objective(self, trial: Any) -> float:
            self._trial = trial
            try:
                return float(super().objective(trial))
            finally:
                self._trial = None

        def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> Any:
            extra = {} if self._trial is None else dict(self._trial.user_attrs.get(ZOO_ENV_KWARGS, {}))
            saved = self.env_kwargs, self.eval_env_kwargs
            self.env_kwargs = {**self.env_kwargs, **extra}
            self.eval_env_kwargs = {**self.eval_env_kwargs, **extra}
            try:
                return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
            finally:
                self.env_kwargs, self.eval_env_kwargs = saved

    return DracoExperimentManager


def _with_conf_file(args: list[str]) -> list[str]:
    algo = next((args[i + 1] for i, a in enumerate(args[:-1]) if a == "--algo"), None)
    algo = algo or next((a.split("=", 1)[1] for a in args if a.startswith("--algo=")), None)
    if algo != _ALGO or any(a in ("-conf", "--conf-file") or a.startswith("--conf-file=") for a in args):
        return args
    path = Path(str(resources.files("sb3_draco").joinpath(HYPERPARAMS_FILE)))
    return [*args, "--conf-file", str(path)]


def main(argv: list[str] | None = None) -> int:
    """
    Run rl-zoo3's ``train`` or ``enjoy`` with DRACO2 registered.

    :param argv: ``["train" | "enjoy", *rl-zoo3 arguments]`` (default: ``sys.argv[1:]``)
    :return: exit code (2: bad usage or rl-zoo3 missing)
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in ("train", "enjoy"):
        print("usage: python -m sb3_draco.zoo train|enjoy [rl-zoo3 arguments]", file=sys.stderr)
        return 2
    try:
        register()
    except ImportError as exc:
        print(
            f"sb3_draco.zoo: error: rl-zoo3 is not installed ({exc}): pip install 'sb3-draco[zoo]'",
            file=sys.stderr,
        )
        return 2
    command, rest = args[0], args[1:]
    sys.argv = [f"rl_zoo3.{command}", *(_with_conf_file(rest) if command == "train" else rest)]
    if command == "train":
        import rl_zoo3.train

        # train() looks the class up in its module's namespace.
        vars(rl_zoo3.train)["ExperimentManager"] = _experiment_manager()
        rl_zoo3.train.train()
    else:
        import rl_zoo3.enjoy

        rl_zoo3.enjoy.enjoy()
    return 0


if __name__ == "__main__":
    sys.exit(main())
