"""The study record and its drivers: what reproduces every results table of the documentation.

Not part of the ``torchrl_sail`` package (nothing in it imports this folder, and it is not installed). Run the
drivers from the repository root: ``python -m studies.walker run 0``, ``python -m studies.peers walker table``;
``studies/README.md`` lists every command and the record's layout.
"""
