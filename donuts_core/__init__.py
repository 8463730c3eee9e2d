"""MuJoCo-free core shared by the kinematic planners and the physics: errors, atomic file
writing, the hardware constants of a DONUT, progress display and the resumable sweep runner."""
