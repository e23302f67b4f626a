# Deployment: filled in by the services issue (router + simulator, world_model, planner, gateway).
name: l2s
services: {}
