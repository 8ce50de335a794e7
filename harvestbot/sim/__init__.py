"""The simulated polytunnel: scenes, the renderer, physics and device emulators (an adapter layer,
imported only by the composition root and tests)."""
