"""hmpc: real-time MPC and hierarchical task control of industrial manipulators."""

__version__ = "0.1.0"
