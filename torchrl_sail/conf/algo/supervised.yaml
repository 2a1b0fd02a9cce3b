# @package _global_
# Deprecated name of algo=bc: `sail algo=supervised ...` runs algo=bc with a warning.
defaults:
  - bc
