"""Running FMUs, knowing nothing of studies: model (reading and checking an FMU), scratch (where
it is unpacked), preflight (its first load, in a child process), plan (the calls of one
simulation of a system of components; a single FMU is a system of one), python_loop (the
reference loop), compiled (master.c and its signature table), stack (initialisation, the loop
chosen, failures), loop_info (which loop runs), runner (FmuRunner: one FMU, also a system's
component), system and system_runner (a system of FMUs), models (either, by its path)."""
