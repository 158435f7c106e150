"""Training loops for the perception models (frames come out of MCAP through replay)."""
