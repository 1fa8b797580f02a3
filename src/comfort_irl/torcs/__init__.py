"""TORCS 1.3.7 (Debian) driven by this project's SCR robot: build, track export, headless races."""
