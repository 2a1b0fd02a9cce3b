# @package _global_
# DAgger (Ross et al. 2011) with the racetrack's oracle as the interactive expert: an UPPER REFERENCE,
# not a peer (it asks the oracle for the action in every state the learner visits). Each round runs
# the current tabular policy for `episodes_per_round` episodes, labels the visited states with the
# oracle's action and refits (labelled action where labelled, uniform elsewhere). Tabular domains only.
algo:
  name: dagger
  rounds: 5000             # SAIL's budget: 5000 x 20 episodes
  episodes_per_round: 20
trainer:
  eval_interval: 50        # rounds between exact evaluations (0: only the start and the end)
