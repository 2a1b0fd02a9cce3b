# The shipped Walker2d-v5 demonstrations: the first 25 of the PPO expert's 1000-step episodes
# (torchrl_sail/assets/mujoco/walker2d/demos_25; the expert and how they were recorded: studies/mujoco/README.md).
#   sail domain=mujoco domain.env_id=Walker2d-v5 algo=sail_reuse demos=walker2d_25
path: ${sail_asset:mujoco/walker2d/demos_25}
