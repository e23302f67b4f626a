# l2s on Kubernetes (docs/deploy.md): `kubectl apply -f deploy/k8s/` after the images are in a
# registry the cluster pulls from (see the image: lines) and the Secret holds real credentials.
apiVersion: v1
kind: Namespace
metadata:
  name: l2s
  labels: {app.kubernetes.io/part-of: l2s}
