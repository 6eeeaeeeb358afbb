"""Seeing a run: MuJoCo renderings of bags (render), and the topics Foxglove shows in 3D
(urdf, tf, foxglove). Everything but `render` runs without GL."""
