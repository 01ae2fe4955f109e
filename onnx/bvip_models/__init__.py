"""Training, evaluation and ONNX export of the bvip guide's learned models.

The Human Motion Predictor (HMP) maps the person's past velocities and received leash tensions to their
next velocity; the Robot Dynamics Model (RDM) maps the robot's past velocities, commands and applied
forces to its next velocity (paper, sections III-B and III-C). Everything here trains on datasets that
the project's simulator writes (`bvip sim dataset`), so every number it reports is simulated.
"""

__version__ = "0.1.0"
