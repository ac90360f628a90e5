"""Scene meshes: the stored format, procedural houses and real-mesh import."""
