# Simulators: run the episodes; replicas share the runs, each served once (the gateway records
# every delivery: deliveries = 1). Scale with `kubectl -n l2s scale deploy/simulator --replicas=N`.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: simulator
  namespace: l2s
  labels: {app.kubernetes.io/name: simulator, app.kubernetes.io/part-of: l2s}
spec:
  replicas: 2
  selector:
    matchLabels: {app.kubernetes.io/name: simulator}
  template:
    metadata:
      labels: {app.kubernetes.io/name: simulator, app.kubernetes.io/part-of: l2s}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 1000, runAsGroup: 1000}
      terminationGracePeriodSeconds: 30
      containers:
        - name: simulator
          image: localhost/l2s/simulator:latest
          imagePullPolicy: IfNotPresent
          env:
            - {name: L2S_ZENOH_MODE, value: client}
            - {name: L2S_ZENOH_CONNECT, value: "tcp/router:7447"}
            - {name: L2S_LOG_LEVEL, value: info}
            - name: L2S_REPLICA
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - {name: L2S_SIM_CONCURRENCY, value: "8"}
            # Zenoh authentication (off until router.json5 turns it on): this service's user
            # and its password file from the Secret
            - {name: L2S_ZENOH_USER, value: ""}
            - {name: L2S_ZENOH_PASSWORD_FILE, value: ""}
          readinessProbe:
            exec: {command: [python, -m, l2s.net.healthcheck, simulator]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 10
          livenessProbe:
            exec: {command: [python, -m, l2s.net.healthcheck, simulator]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 10
            failureThreshold: 5
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {memory: 2Gi}
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: zenoh-credentials, mountPath: /etc/l2s/secret, readOnly: true}
      volumes:
        - name: zenoh-credentials
          secret: {secretName: l2s-zenoh-credentials, optional: true}
