# Zenoh usrpwd credentials (the bus security work, docs/security.md): the router's dictionary
# file (one `user:password` line per service user) and one password file per service, mounted
# at /etc/l2s/secret. PLACEHOLDERS: replace every value before enabling authentication, e.g.
#   kubectl -n l2s create secret generic l2s-zenoh-credentials --dry-run=client -o yaml \
#     --from-file=credentials.txt --from-file=simulator.password ... | kubectl apply -f -
# Unused until router.json5 (10-zenoh-config.yaml) turns authentication on.
apiVersion: v1
kind: Secret
metadata:
  name: l2s-zenoh-credentials
  namespace: l2s
  labels: {app.kubernetes.io/part-of: l2s}
type: Opaque
stringData:
  credentials.txt: |
    # user:password, one per line (placeholder)
  simulator.password: "REPLACE-ME"
  planner.password: "REPLACE-ME"
  world_model.password: "REPLACE-ME"
  gateway.password: "REPLACE-ME"
