# An open bus (no Zenoh authentication or access control), for a trusted single host:
#   docker compose -f compose.yaml -f compose.open.yaml up
# compose.yaml's default is the secure bus (docs/security.md); this blanks its settings.
services:
  router:
    environment:
      L2S_ZENOH_CONFIG: ""
  simulator:
    environment: {L2S_ZENOH_USER: "", L2S_ZENOH_PASSWORD_FILE: ""}
  planner:
    environment: {L2S_ZENOH_USER: "", L2S_ZENOH_PASSWORD_FILE: ""}
  world_model:
    environment: {L2S_ZENOH_USER: "", L2S_ZENOH_PASSWORD_FILE: ""}
  gateway:
    environment: {L2S_ZENOH_USER: "", L2S_ZENOH_PASSWORD_FILE: ""}
