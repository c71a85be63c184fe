"""Compiled parts of moirl_ros (built by setup.py's native_extensions()).

Import through :mod:`moirl_ros.core.residuals`, which falls back to Python when the extension
is missing; importing ``moirl_ros.native._native`` directly raises ImportError then.
"""
