"""Running FMUs, knowing nothing of studies: model (reading and checking an FMU), scratch (where
it is unpacked), preflight (its first load, in a child process), plan (the calls of one
simulation), python_loop (the reference loop), compiled (master.c and its signature table),
runner (FmuRunner, which ties them together)."""
