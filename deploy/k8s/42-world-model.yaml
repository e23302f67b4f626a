# The world model (goal proposals) on CPU. On a GPU node apply gpu/world-model-gpu.yaml instead
# (same Deployment name: it replaces this one; needs the NVIDIA device plugin).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: world-model
  namespace: l2s
  labels: {app.kubernetes.io/name: world-model, app.kubernetes.io/part-of: l2s}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: world-model}
  template:
    metadata:
      labels: {app.kubernetes.io/name: world-model, app.kubernetes.io/part-of: l2s}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 1000, runAsGroup: 1000}
      terminationGracePeriodSeconds: 30
      containers:
        - name: world-model
          image: localhost/l2s/world_model:latest
          imagePullPolicy: IfNotPresent
          env:
            - {name: L2S_ZENOH_MODE, value: client}
            - {name: L2S_ZENOH_CONNECT, value: "tcp/router:7447"}
            - {name: L2S_LOG_LEVEL, value: info}
            - name: L2S_REPLICA
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - {name: L2S_TORCH_THREADS, value: "1"}
            # Zenoh authentication (off until router.json5 turns it on): this service's user
            # and its password file from the Secret
            - {name: L2S_ZENOH_USER, value: ""}
            - {name: L2S_ZENOH_PASSWORD_FILE, value: ""}
          readinessProbe:
            exec: {command: [python, -m, l2s.net.healthcheck, world_model]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 10
          livenessProbe:
            exec: {command: [python, -m, l2s.net.healthcheck, world_model]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 10
            failureThreshold: 5
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 3Gi}
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: zenoh-credentials, mountPath: /etc/l2s/secret, readOnly: true}
      volumes:
        - name: zenoh-credentials
          secret: {secretName: l2s-zenoh-credentials, optional: true}
