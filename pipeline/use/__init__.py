"""The inference commands, one module a method (`langvideo classify | locate | forecast | rollout`; `flow VIDEO` and
`ask` live with their stages): each a thin typer `command` over its stage's own code, reading a user's own input
and the pipeline's trained folder (or a paper-tier one), registered by pipeline/cli.py. Shared pieces (reading an
image or video, writing an output file it may replace) are in `pipeline/use/files.py`."""
