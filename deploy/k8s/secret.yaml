# The two tokens. Replace both values before applying, or create the Secret yourself:
#   kubectl -n neatwalk create secret generic neatwalk-tokens \
#     --from-literal=NEATWALK_CLIENT_TOKEN=... --from-literal=NEATWALK_WORKER_TOKEN=...
apiVersion: v1
kind: Secret
metadata:
  name: neatwalk-tokens
type: Opaque
stringData:
  NEATWALK_CLIENT_TOKEN: change-me-client
  NEATWALK_WORKER_TOKEN: change-me-worker
