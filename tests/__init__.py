"""rolldeck's tests (a package so that `tests.fakes` imports the same way under any pytest invocation)."""
