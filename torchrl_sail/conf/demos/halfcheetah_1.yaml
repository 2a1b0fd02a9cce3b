# The shipped HalfCheetah-v5 demonstrations: the first 1 of the PPO expert's 1000-step episodes
# (torchrl_sail/assets/mujoco/halfcheetah/demos_1; the expert and how they were recorded: studies/mujoco/README.md).
#   sail domain=mujoco domain.env_id=HalfCheetah-v5 algo=sail_reuse demos=halfcheetah_1
path: ${sail_asset:mujoco/halfcheetah/demos_1}
