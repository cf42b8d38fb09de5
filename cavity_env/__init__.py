"""cavity-env: a Gymnasium environment for contact manipulation of hollow soft organs.

Importing the package registers the environment ids; it does no other work.
"""

__version__ = "0.1.0"
