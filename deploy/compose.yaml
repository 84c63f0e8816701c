# SITL + autopilot + Zenoh router on one private network (podman compose / docker compose, from deploy/):
#   docker compose -f deploy/compose.yaml up --build
# Addresses are fixed because the vehicle link takes explicit endpoints (no multicast scouting):
#   172.28.0.10  sitl          listens tcp/172.28.0.10:7447 (vehicle link, Zenoh peer, deploy/zenoh/peer.json5)
#   172.28.0.11  autopilot     connects to the SITL; sends MAVLink telemetry to the GCS on the host (gateway)
#   172.28.0.12  zenoh-router  connects to the SITL, listens tcp/0.0.0.0:7447, published on the host's loopback
#                              only (127.0.0.1:7447) for monitoring tools using deploy/zenoh/client.json5
# The control loop (sitl <-> autopilot) is peer to peer and does not go through the router, so a router
# restart cannot stall it.
name: remus

services:
  sitl:
    build:
      context: ..
      dockerfile: deploy/Containerfile
    image: remus-autopilot:latest
    entrypoint: ["sitl", "vehicle"]
    command: ["--link", "zenoh:tcp/172.28.0.10:7447", "--vehicle-id", "1", "--realtime", "--duration", "31536000"]
    networks:
      remus:
        ipv4_address: 172.28.0.10
    volumes:
      - sitl-state:/var/lib/remus
    restart: on-failure
    stop_signal: SIGTERM
    # Healthy once its Zenoh listen endpoint accepts connections (the vehicle link the others connect to).
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('172.28.0.10', 7447), 2).close()"]
      interval: 5s
      timeout: 3s
      start_period: 120s
      retries: 3

  autopilot:
    image: remus-autopilot:latest
    depends_on:
      sitl:
        condition: service_healthy
    entrypoint: ["autopilot"]
    command:
      - "--mavlink"
      - "udp:172.28.0.1:14550"           # the network gateway = the host, where QGC listens on udp 14550
      - "--vehicle"
      - "zenoh:tcp/172.28.0.10:7447"     # the SITL's listen endpoint
      - "--vehicle-id"
      - "1"
      - "--realtime"
    networks:
      remus:
        ipv4_address: 172.28.0.11
    volumes:
      - autopilot-state:/var/lib/remus
    read_only: true                      # only the state volume is writable (numba cache)
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    restart: on-failure
    stop_signal: SIGTERM

  zenoh-router:
    image: eclipse/zenoh:1.10.2
    depends_on:
      sitl:
        condition: service_healthy
    command: ["--no-multicast-scouting", "-l", "tcp/0.0.0.0:7447", "-e", "tcp/172.28.0.10:7447"]
    networks:
      remus:
        ipv4_address: 172.28.0.12
    ports:
      - "127.0.0.1:7447:7447/tcp"
    restart: on-failure

networks:
  remus:
    driver: bridge
    ipam:
      config:
        - subnet: 172.28.0.0/24
          gateway: 172.28.0.1

volumes:
  sitl-state:
  autopilot-state:
