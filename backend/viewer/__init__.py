"""``swarmdeck view``: a viser live view of one run's battlefield and curves.

The viewer is a pure client of the backend's HTTP API and live WebSocket (``api``): it never
opens the database and never imports torch. ``frames`` turns the API's trajectory frames into
arrays, ``scene`` draws them with viser's batched primitives, ``curves`` keeps the uPlot charts,
``viewer`` holds the playback state and follows the live stream, and ``cli`` is the command.
"""
