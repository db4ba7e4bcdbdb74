"""JAX settings shared by the numerical modules.

Importing any numerical module of gesture-prims turns on ``jax_enable_x64`` so
that arrays are float64 unless the caller passes float32 (the accelerator mode:
every function keeps the floating dtype of its inputs).
"""

import jax

jax.config.update("jax_enable_x64", True)
