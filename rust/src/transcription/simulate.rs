//! Simulation mode (MATH.md §6): placeholder while the module is written.
