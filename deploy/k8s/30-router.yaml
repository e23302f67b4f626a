# l2s's own Zenoh router (python -m l2s.net.router; image target `router`). Every service is a
# Zenoh client of it, through the Service `router` (tcp/router:7447). One replica: the clients
# reconnect to it after a restart (the bus's liveliness handles the outage).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: router
  namespace: l2s
  labels: {app.kubernetes.io/name: router, app.kubernetes.io/part-of: l2s}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: router}
  template:
    metadata:
      labels: {app.kubernetes.io/name: router, app.kubernetes.io/part-of: l2s}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 1000, runAsGroup: 1000}
      containers:
        - name: router
          image: localhost/l2s/router:latest
          imagePullPolicy: IfNotPresent
          env:
            - {name: L2S_ZENOH_CONFIG, value: /etc/l2s/zenoh/router.json5}
          ports:
            - {name: zenoh, containerPort: 7447, protocol: TCP}
          readinessProbe:
            tcpSocket: {port: zenoh}
            periodSeconds: 5
          livenessProbe:
            tcpSocket: {port: zenoh}
            initialDelaySeconds: 10
            periodSeconds: 10
          resources:
            requests: {cpu: 100m, memory: 64Mi}
            limits: {memory: 256Mi}
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: zenoh-config, mountPath: /etc/l2s/zenoh, readOnly: true}
            - {name: zenoh-credentials, mountPath: /etc/l2s/secret, readOnly: true}
      volumes:
        - name: zenoh-config
          configMap: {name: l2s-zenoh}
        - name: zenoh-credentials
          secret: {secretName: l2s-zenoh-credentials, optional: true}
---
apiVersion: v1
kind: Service
metadata:
  name: router
  namespace: l2s
  labels: {app.kubernetes.io/name: router, app.kubernetes.io/part-of: l2s}
spec:
  selector: {app.kubernetes.io/name: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: zenoh, protocol: TCP}
