# The paper profile: every Config default is the paper's value (or, where the paper is silent,
# ours for a 2-core CPU; docs/decisions.md), and a default's one home is its library
# dataclass (pipeline/defaults.py). So this profile changes nothing; another profile
# (configs/smoke.yaml) carries only what differs. Every value of every op, as a run gets it:
#     .venv/bin/python -m pipeline.profile configs/paper.yaml
ops: {}
