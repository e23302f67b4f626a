# The gateway (HTTP API, web viewer, SQLite results database on a PersistentVolumeClaim).
# One replica: SQLite has one writer; the StatefulSet keeps its volume across restarts and
# rescheduling. Reach it with `kubectl -n l2s port-forward svc/gateway 8000:8000`, or put an
# Ingress in front of the Service. L2S_API_TOKEN from the Secret l2s-api (optional).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: gateway
  namespace: l2s
  labels: {app.kubernetes.io/name: gateway, app.kubernetes.io/part-of: l2s}
spec:
  serviceName: gateway
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: gateway}
  template:
    metadata:
      labels: {app.kubernetes.io/name: gateway, app.kubernetes.io/part-of: l2s}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 1000, runAsGroup: 1000, fsGroup: 1000}
      terminationGracePeriodSeconds: 30
      containers:
        - name: gateway
          image: localhost/l2s/gateway:latest
          imagePullPolicy: IfNotPresent
          env:
            - {name: L2S_ZENOH_MODE, value: client}
            - {name: L2S_ZENOH_CONNECT, value: "tcp/router:7447"}
            - {name: L2S_LOG_LEVEL, value: info}
            - name: L2S_REPLICA
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - {name: L2S_HOST, value: 0.0.0.0}
            - {name: L2S_PORT, value: "8000"}
            - {name: L2S_DB, value: /data/l2s.db}
            - name: L2S_API_TOKEN
              valueFrom: {secretKeyRef: {name: l2s-api, key: token, optional: true}}
            # Zenoh authentication (off until router.json5 turns it on)
            - {name: L2S_ZENOH_USER, value: ""}
            - {name: L2S_ZENOH_PASSWORD_FILE, value: ""}
          ports:
            - {name: http, containerPort: 8000, protocol: TCP}
          readinessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
            timeoutSeconds: 5
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            initialDelaySeconds: 30
            periodSeconds: 30
            timeoutSeconds: 5
            failureThreshold: 5
          resources:
            requests: {cpu: 250m, memory: 512Mi}
            limits: {memory: 2Gi}
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: zenoh-credentials, mountPath: /etc/l2s/secret, readOnly: true}
      volumes:
        - name: zenoh-credentials
          secret: {secretName: l2s-zenoh-credentials, optional: true}
  volumeClaimTemplates:
    - metadata:
        name: data
        labels: {app.kubernetes.io/name: gateway, app.kubernetes.io/part-of: l2s}
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 1Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: gateway
  namespace: l2s
  labels: {app.kubernetes.io/name: gateway, app.kubernetes.io/part-of: l2s}
spec:
  selector: {app.kubernetes.io/name: gateway}
  ports:
    - {name: http, port: 8000, targetPort: http, protocol: TCP}
