"""Episode seeds of a training run: which seeds each part of a run may use, so that none is reused.

A run with seed K owns the episode seeds ``[base, base + SEEDS_PER_RUN)``, ``base = TRAINING_SEED_BASE +
SEEDS_PER_RUN * K``. An episode seed is the ``seed`` of a batch reset (``env.reset(seed=s)``; the environments
of the batch then draw from generators seeded by ``(s, env index)``). Offsets inside the range::

    [0, 50 000)         stage-1 / end-to-end iterations (the trainer resets with config.seed + iteration)
    50 000 + r          the stage-2 collection (r > 0: round r of the relabelled student rollouts; after the
                        R rounds, 50 000 + R + 1: the student's own rollouts that judge the encoder)
    50 900              `hybrid-transport probe-encoder`: the student's rollouts that judge a finished encoder
    55 000              the expert runs that give the expert start states
    [60 000, 80 000)    stage-3 iterations
    80 000 + 1009 j     held-out evaluation during training (object j of the scenario): checkpoint selection
    90 000 + 1009 j     held-out evaluation at the end of a stage: best against last, the stage-2 report

Checkpoints list the training ranges (``training_seed_ranges``) so that evaluation can refuse overlapping
seeds; the shipped evaluation scenarios use seeds below 10^6, training seeds are at least 10^9. The held-out
seeds of one run are disjoint from its training seeds, and from those of every other run seed.
"""

from __future__ import annotations

from hybrid_transport.config.scenario import OBJECT_SEED_STRIDE

TRAINING_SEED_BASE = 1_000_000_000
SEEDS_PER_RUN = 100_000
STAGE1_SEED_OFFSET = 0
STAGE2_SEED_OFFSET = 50_000
ENCODER_PROBE_SEED_OFFSET = 50_900
EXPERT_START_SEED_OFFSET = 55_000
STAGE3_SEED_OFFSET = 60_000
SELECTION_SEED_OFFSET = 80_000
FINAL_EVAL_SEED_OFFSET = 90_000
MAX_RUN_SEED = (2**31 - 1 - TRAINING_SEED_BASE) // SEEDS_PER_RUN - 1


def seed_base(run_seed: int) -> int:
    """The first episode seed of run seed ``run_seed``."""
    if not 0 <= run_seed <= MAX_RUN_SEED:
        raise ValueError(f"run seed must be in [0, {MAX_RUN_SEED}], got {run_seed}")
    return TRAINING_SEED_BASE + SEEDS_PER_RUN * run_seed


def stage_seed_budget(offset: int) -> int:
    """Iterations (one reset seed each) that the MAPPO stage starting at ``offset`` may use."""
    return {STAGE1_SEED_OFFSET: STAGE2_SEED_OFFSET, STAGE3_SEED_OFFSET: SELECTION_SEED_OFFSET - STAGE3_SEED_OFFSET}[
        offset]


def held_out_seed(run_seed: int, offset: int) -> int:
    """The ``evaluation.seed`` of a held-out evaluation (``SELECTION_SEED_OFFSET`` or ``FINAL_EVAL_SEED_OFFSET``)."""
    return seed_base(run_seed) + offset


def max_objects_per_evaluation() -> int:
    """Objects a held-out evaluation may hold before its seeds would reach the next range."""
    return (FINAL_EVAL_SEED_OFFSET - SELECTION_SEED_OFFSET) // OBJECT_SEED_STRIDE
