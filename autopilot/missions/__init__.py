"""Missions: items and their progress, fence and rally items, the geofence and the path round it,
and the feasibility checks of an uploaded mission."""
