"""rolldeck viewer: the viser web app (episode browser, 3D scene, timeline)."""
