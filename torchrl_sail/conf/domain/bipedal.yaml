# @package _global_
# Deprecated name of domain=walker: `sail domain=bipedal ...` runs domain=walker with a warning.
defaults:
  - walker
