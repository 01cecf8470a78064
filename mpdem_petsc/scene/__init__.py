"""What is solved, before any PETSc object exists: the parameter schema (units, ranges, defaults),
scene files (TOML) and presets, the geometry of sphere centres, mesh and overlap regions, the wave
scene's layout, and `resolve`, which turns a preset or file with overrides into validated parameters
and the runs (`runs.Run`) a scene needs.
"""

__all__ = ["files", "geometry", "resolve", "runs", "schema", "wave"]
