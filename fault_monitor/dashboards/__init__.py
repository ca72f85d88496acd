"""Dashboards: a Foxglove WebSocket bridge and a zero-install status page.

bridge_node          `dashboard_bridge`: ROS topics to Foxglove / Lichtblick clients
foxglove_server      the bridge's WebSocket server: the router, channels, batched forwarding
foxglove_v1          one foxglove.websocket.v1 connection served by the bridge itself
foxglove_sdk         foxglove-sdk's server behind the router, for foxglove.sdk.v1 clients
fanout               Message Data frames, encoded once per group of alike clients
foxglove_protocol    the Foxglove WebSocket protocol as plain data
foxglove_client      a minimal client, for tests, benches and debugging
status_page_node     `dashboard`: the status page's ROS node
status_page_server   the status page's HTTP + WebSocket server
live_status          what the status page shows, as plain data
streams              which topics are streamed and how 1 kHz ones are thinned
ros_topics           topic types, subscription QoS, raw readers taken in batches, ServingNode
access               who may connect: Host and Origin checks, the connection cap
incidents            refused and idle connections: counted, logged sparingly
event_loop           an asyncio loop in its own thread for the servers, periodic calls
static/              the page's files (no CDN, no build step)
"""
