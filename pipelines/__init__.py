"""rolldeck pipelines: sim tasks, models, training, rollouts, experiments, CLI."""
