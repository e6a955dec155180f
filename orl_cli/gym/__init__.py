"""Gymnasium both ways: an orl world as a Gymnasium environment (``env``) and Gymnasium grid
environments imported as orl worlds (``importer``). The only room that imports gymnasium.

``import orl_cli.gym`` registers ``orl/Grid-v0`` (``env.py``), as it did before the rooms.
"""

from .env import ENV_ID, GridEnv

__all__ = ["ENV_ID", "GridEnv"]
