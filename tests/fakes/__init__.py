"""Fakes for tests and benchmarks, never shipped in a package.

- `episodes`: synthetic, deterministic episode records and whole episodes (no simulator).
- `perception`: copies of recorded episodes with synthetic perception outputs (a noisy
  oracle of slots, affordances and latents, marked `encoder = "synthetic-oracle"`).

Import them as `from tests.fakes.episodes import write_episode`. `tests/` is a package, so
pytest puts the repo root on `sys.path` whichever way it is started; the bench scripts put
it there themselves.
"""
