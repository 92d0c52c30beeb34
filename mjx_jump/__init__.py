"""mjx_jump: a pure-JAX, MJX-vmapped jumping stack for the Unitree Go1 (WBC, QP, estimator, ARS)."""
