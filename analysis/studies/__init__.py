"""The studies' own scoring: one module per study (and one for its figures) that reads an
experiment folder back and writes its report.

A study module holds what is particular to one study of `SEEDS.md`: the tables and
figures it publishes, computed only from the recordings, training runs and files that
the folder's manifest lists (`manifest`, the typed `experiment.json`). The generic
metrics, replay and run report stay in `analysis`; `pipelines.experiments` runs the
studies (record, train, evaluate) and calls these modules for the report stage.

- `bc_pour`, `bc_pour_plots`: study A's policy table (`rolldeck experiment bc-pour`).
- `vae_objects`, `vae_objects_plots`: study B's object-count study (`rolldeck experiment vae-objects`).
- `manifest`: the experiment manifest and each experiment's folder layout.
"""
