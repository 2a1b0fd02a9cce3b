# The supervised baseline only: the demonstrated action where demonstrated, uniform elsewhere.
name: supervised
