"""The media layer: figures (matplotlib) and headless videos of the MuJoCo plant."""
