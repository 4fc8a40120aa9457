"""The sketch wing: strokes and their math, seed shapes, file formats, pictures, the
environment's raster, Vinci's procedural doodles, and the read-only view a reward receives.
It imports nothing above it (only the leaves ``errors``, ``fileio``, ``seeding``)."""
