"""The fuzz suite: damaged recordings through every reading command.

`corpus` builds sound recordings, `mutations` damages copies of them (seeded), `harness`
runs each case through the commands in this process and judges the outcome. `test_fuzz`
runs about 100 cases in `make test`; `python -m tests.fuzz --cases 10000` (`make fuzz`)
runs many more and prints the counts.
"""
