"""Compatibility re-exports of the evaluation toolkit, which lives in four modules by concern.

* :mod:`policies.episodes`    the episode-file schema, drawing episodes, protocol seeds and shares
* :mod:`policies.checkpoints` checkpoint paths, manifests, loading policies and seed-model families
* :mod:`policies.rollouts`    actors, the batched and single-env rollouts, the protocol run
* :mod:`policies.reporting`   result and timing rows, markdown tables beside the paper's, figures

New code imports from those modules; the names below keep older imports working.
"""

from policies.checkpoints import (
    LEARNED_METHODS,
    SEEDS,
    MissingCheckpointError,
    checkpoint_path,
    family_paths,
    load_family,
    load_policy,
    read_manifest,
    trained_sensor,
)
from policies.episodes import (
    EPISODES_FILE,
    EVAL_SEED,
    PRETRAINED_DIR,
    EpisodeSet,
    episode_document,
    episode_seeds,
    generate_episode_sets,
    load_episode_file,
    parse_episode_sets,
    protocol_chunks,
)
from policies.reporting import PAPER_TABLE, markdown_table, paper_entry, result_row, save_trajectory_figure
from policies.rollouts import (
    Actor,
    EpisodeResult,
    evaluate_actors,
    model_actor,
    pad_observations,
    run_batch,
    run_episode,
)

__all__ = [
    "EPISODES_FILE",
    "EVAL_SEED",
    "LEARNED_METHODS",
    "PAPER_TABLE",
    "PRETRAINED_DIR",
    "SEEDS",
    "Actor",
    "EpisodeResult",
    "EpisodeSet",
    "MissingCheckpointError",
    "checkpoint_path",
    "episode_document",
    "episode_seeds",
    "evaluate_actors",
    "family_paths",
    "generate_episode_sets",
    "load_episode_file",
    "load_family",
    "load_policy",
    "markdown_table",
    "model_actor",
    "pad_observations",
    "paper_entry",
    "parse_episode_sets",
    "protocol_chunks",
    "read_manifest",
    "result_row",
    "run_batch",
    "run_episode",
    "save_trajectory_figure",
    "trained_sensor",
]
