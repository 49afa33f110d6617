"""Evaluation: rollouts, metrics, reports and renders. The file kinds the renderers write are known here, so
that a command can refuse a bad output path before it plays any episode."""

STILL_SUFFIXES = (".png", ".svg", ".pdf")
ANIMATION_SUFFIXES = (".gif", ".mp4")
