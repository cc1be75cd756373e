# Two containers on the host's vcan0: the emulated drive and the host supervisor.
#
#   sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit --exit-code-from host
#
# network_mode: host puts both containers in the host's network namespace, so
# SocketCAN's vcan0 there is theirs too (CAN does not go through Docker's
# bridge networks).  PMSM_VCAN_CHANNEL picks another interface.  The host's
# log lands in out/logs/run.log of the repository.
x-image: &image
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: pmsm-drive-emu:latest
  network_mode: host
  init: true

services:
  drive:
    <<: *image
    entrypoint: ["pmsm-drive"]
    command:
      - --interface
      - socketcan
      - --channel
      - ${PMSM_VCAN_CHANNEL:-vcan0}
      - --node-id
      - "1"
      - --pacing
      - realtime
    restart: "no"

  host:
    <<: *image
    entrypoint: ["pmsm-host"]
    command:
      - run
      - scenarios/case2_step.toml
      - --interface
      - socketcan
      - --channel
      - ${PMSM_VCAN_CHANNEL:-vcan0}
      - --pacing
      - realtime
      - --log
      - /logs/run.log
    volumes:
      - ../out/logs:/logs
    depends_on:
      drive:
        condition: service_started
    restart: "no"
