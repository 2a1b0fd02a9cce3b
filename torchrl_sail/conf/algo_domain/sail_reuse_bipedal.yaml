# @package _global_
# domain=bipedal is the deprecated name of domain=walker.
defaults:
  - sail_reuse_walker
