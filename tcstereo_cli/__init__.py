"""tcstereo: temporally consistent disparity and depth from rectified stereo video."""

__version__ = "0.1.0"
