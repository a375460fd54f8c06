"""Main job: the paper reproduction with the default config (`python experiments/run.py`).

Hydra composes `configs/config.yaml`; overrides such as `discretization.g_f=0.25`,
`experiment=smoke` or `-m discretization.M=2,3,4` work as usual. Every run directory
gets `summary.json`, figures, tables and Q tables (see README "Outputs").
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from multires_q.config import register_configs  # noqa: E402

register_configs()


@hydra.main(version_base="1.3", config_path=str(ROOT / "configs"), config_name="config")
def main(cfg: DictConfig) -> None:
    """Run one experiment in Hydra's run directory (or the `resume=` directory)."""
    from multires_q.cli import run_from_dictconfig

    run_from_dictconfig(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
