"""Training: the policy (train_policy.py, behaviour cloning), the LCB planner (train_lcb.py),
and the step dataset both share (step_dataset.py). Import-light: modules import torch inside."""
