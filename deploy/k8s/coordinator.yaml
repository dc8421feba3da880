# The coordinator: one replica that owns the population and its SQLite store, kept on a
# PersistentVolumeClaim so a restarted pod resumes every running experiment.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: neatwalk-coordinator
  labels: {app.kubernetes.io/name: neatwalk, app.kubernetes.io/component: coordinator}
spec:
  replicas: 1
  serviceName: neatwalk-coordinator
  selector:
    matchLabels: {app.kubernetes.io/name: neatwalk, app.kubernetes.io/component: coordinator}
  template:
    metadata:
      labels: {app.kubernetes.io/name: neatwalk, app.kubernetes.io/component: coordinator}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      terminationGracePeriodSeconds: 30
      containers:
        - name: coordinator
          image: neatwalk
          args: ["coordinator", "serve", "--listen", "0.0.0.0:50051", "--data", "/data/store"]
          envFrom:
            - secretRef: {name: neatwalk-tokens}
          env:
            - {name: RUST_LOG, value: info}
          ports:
            - {name: grpc, containerPort: 50051}
          # The standard gRPC health service (grpc.health.v1) the coordinator serves.
          readinessProbe:
            grpc: {port: 50051}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50051}
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests: {cpu: 250m, memory: 256Mi}
            limits: {memory: 2Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 5Gi}
