"""The training config: its structured schema (``schema``, registered with Hydra's ConfigStore on
import), the checks of a composed config (``checks``) and the named choices a name is checked
against and a builder reads (``choices``). The names most code needs are re-exported here."""

from pursuit.config import choices  # noqa: F401
from pursuit.config.checks import MAX_SEED, UPPER_BOUNDS, unknown_key, validate  # noqa: F401
from pursuit.config.schema import (  # noqa: F401
    CONF_DIR,
    SCHEMAS,
    AlgorithmConfig,
    BaselineConfig,
    ChaseStartConfig,
    Config,
    ConfigError,
    CurriculumConfig,
    EvalConfig,
    LoggerConfig,
    ModelConfig,
    TrainConfig,
    observation_blocks,
    register_configs,
)
