"""Dashboards: a Foxglove WebSocket bridge and a zero-install status page.

bridge_node          `dashboard_bridge`: ROS topics to Foxglove / Lichtblick clients
foxglove_server      the bridge's WebSocket server (both subprotocols)
foxglove_protocol    the Foxglove WebSocket protocol as plain data
foxglove_client      a minimal client, for tests, benches and debugging
status_page_node     `dashboard`: the status page's ROS node
status_page_server   the status page's HTTP + WebSocket server
live_status          what the status page shows, as plain data
streams              which topics are streamed and how 1 kHz ones are thinned
ros_topics           topic types, subscription QoS, raw forwarding
event_loop           an asyncio loop in its own thread for the servers
static/              the page's files (no CDN, no build step)
"""
