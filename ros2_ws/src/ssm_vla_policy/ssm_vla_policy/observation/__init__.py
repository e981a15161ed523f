"""The observation pipeline without ROS: image decoding, crop/resize, time synchronisation, sources.

The camera_ingest node wires these to topics; tests import them with no ROS graph.
"""
