# neatwalk on Kubernetes: `kubectl apply -k deploy/k8s` (after editing secret.yaml).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: neatwalk
resources:
  - namespace.yaml
  - secret.yaml
  - coordinator.yaml
  - service.yaml
  - worker.yaml
  - worker-hpa.yaml
images:
  # Point this at the registry that holds the image built from deploy/Dockerfile.
  - name: neatwalk
    newName: neatwalk
    newTag: latest
