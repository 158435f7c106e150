"""The studies as pipelines: `rolldeck experiment bc-pour` (study A's policy table) and
`rolldeck experiment vae-objects` (study B's object-count study), end to end from recordings."""
