# Workers: stateless, any number; each connects out to the coordinator, so it needs no
# Service. SIGTERM lets a worker finish its leased genomes before it leaves.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: neatwalk-worker
  labels: {app.kubernetes.io/name: neatwalk, app.kubernetes.io/component: worker}
spec:
  replicas: 2
  selector:
    matchLabels: {app.kubernetes.io/name: neatwalk, app.kubernetes.io/component: worker}
  template:
    metadata:
      labels: {app.kubernetes.io/name: neatwalk, app.kubernetes.io/component: worker}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001}
      terminationGracePeriodSeconds: 30
      containers:
        - name: worker
          image: neatwalk
          args: ["worker", "--connect", "http://neatwalk-coordinator:50051", "--threads", "1"]
          env:
            # Workers get only the worker token.
            - name: NEATWALK_WORKER_TOKEN
              valueFrom:
                secretKeyRef: {name: neatwalk-tokens, key: NEATWALK_WORKER_TOKEN}
            - {name: RUST_LOG, value: info}
          # One evaluation thread per pod and one core requested: the autoscaler then
          # counts cores, and a busy pod reads ~100 % of its request.
          resources:
            requests: {cpu: "1", memory: 256Mi}
            limits: {cpu: "1", memory: 1Gi}
