# The viewer (crate furuta-viewer): a live view of the graph for Foxglove over its WebSocket protocol,
# without ROS 2. `furuta node viewer -p port:=8765` (in a process of several nodes: -p viewer:port:=8765),
# or `furuta train --viewer 8765`. ROS 2 parameter-file form, section `viewer`; unknown keys are rejected.
viewer:
  ros__parameters:
    port: 8765             # TCP port of the WebSocket server (Foxglove's default; 0: any free port); range [0, 65535]
    address: 127.0.0.1     # this machine only; 0.0.0.0 serves every interface (a lab network; no authentication)
    queue: 64              # batches (of up to 64 messages) queued to the server thread; a full queue drops, counted, never waits
    client_backlog: 1024   # messages kept per client; a client that falls behind loses the oldest
