# The router's Zenoh JSON5 config, mounted at /etc/l2s/zenoh (L2S_ZENOH_CONFIG). As shipped: no
# authentication. To switch usrpwd authentication and access control on (the bus security
# work, docs/security.md), add to router.json5:
#   transport: { auth: { usrpwd: { dictionary_file: "/etc/l2s/secret/credentials.txt" } } },
#   access_control: { enabled: true, default_permission: "deny", rules: [...], subjects: [...],
#                     policies: [...] },
# fill the Secret l2s-zenoh-credentials (20-secret.yaml), and set L2S_ZENOH_USER on each
# service (its Deployment's env) to its user name.
apiVersion: v1
kind: ConfigMap
metadata:
  name: l2s-zenoh
  namespace: l2s
  labels: {app.kubernetes.io/part-of: l2s}
data:
  router.json5: |
    {
      mode: "router",
      listen: { endpoints: ["tcp/0.0.0.0:7447"] },
      scouting: { multicast: { enabled: false } },
    }
