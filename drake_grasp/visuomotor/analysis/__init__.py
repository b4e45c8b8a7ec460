"""Replays and comparisons of stored visuomotor campaigns, each runnable as
`python -m drake_grasp.visuomotor.analysis.NAME` (close, stops, contacts, compare)."""
