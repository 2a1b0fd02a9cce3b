"""Ready experiments of the paper: each builds its domain's pieces and runs the trainer."""
