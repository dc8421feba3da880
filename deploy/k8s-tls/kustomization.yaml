# TLS on top of deploy/k8s: `kubectl apply -k deploy/k8s-tls` after
#   kubectl -n neatwalk create secret generic neatwalk-tls \
#     --from-file=ca.pem --from-file=server.pem --from-file=server.key
# (a server certificate naming neatwalk-coordinator, signed by the CA in ca.pem).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../k8s
patches:
  - path: coordinator.yaml
  - path: worker.yaml
