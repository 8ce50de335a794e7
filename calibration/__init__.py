"""Offline calibration tools (light model fit, camera-to-arm extrinsics, ISO 9283 repeatability)
and per-robot calibration data (``calibration/data``)."""
