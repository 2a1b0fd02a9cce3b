# @package _global_
# The supervised baseline only: behaviour cloning (walker, gym) or the paper's tabular
# supervised policy (racetrack: the demonstrated action where demonstrated, uniform elsewhere).
# Its settings are the domain's (domain.bc_*).
algo:
  name: bc
