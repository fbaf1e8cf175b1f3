"""Running FMUs: the FMU runner, the Python reference loop and the compiled loop (master.c). Knows nothing of studies."""
