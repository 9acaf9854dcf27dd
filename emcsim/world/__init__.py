"""The static world: seeded maps, reference paths, regions."""
