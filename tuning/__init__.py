"""Gain tuning: per-speed gain schedules by CMA-ES / scipy search over batched laps (see docs/tuning.md).

Modules: ``space`` (GainSpace), ``objective`` (Weights, Scenarios), ``evaluate`` (batched rollouts),
``optimizers`` (ask/tell), ``journal``, ``parallel`` (Evaluator), ``runner`` (TuneConfig, tune),
``report``, ``cli`` (``lanenav tune``), ``bench``. Importing this package imports nothing heavy.
"""

from __future__ import annotations
