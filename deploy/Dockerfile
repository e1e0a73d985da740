# The steer-by-wire prototype in a container image: every node, the router and the console (`sbw <command>`).
# Build from the repository root:  docker build -f deploy/Dockerfile -t sbw-teleop .
# Run one node:                    docker run --rm --network host sbw-teleop wheel -c deploy/client.json5
# The whole set-up on one machine: docker compose -f deploy/compose.yaml up   (see deploy/README.md)
FROM python:3.11-slim

WORKDIR /opt/sbw
COPY pyproject.toml README.md ./
COPY foundation foundation
COPY wheel_node wheel_node
COPY controller_node controller_node
COPY handwheel_node handwheel_node
COPY netdelay netdelay
COPY console console
COPY recording recording
COPY sim sim
COPY sbw sbw
COPY deploy deploy
RUN pip install --no-cache-dir .

# root in the container: SCHED_FIFO (--rt-priority, with compose's cap_add SYS_NICE) needs the capability
# Zenoh router / peers, and the browser console
EXPOSE 7447 8080
ENTRYPOINT ["sbw"]
CMD ["--help"]
