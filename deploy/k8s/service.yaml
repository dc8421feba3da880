# Workers and clients reach the coordinator here (port 50051, gRPC over h2c; see the
# README for TLS).
apiVersion: v1
kind: Service
metadata:
  name: neatwalk-coordinator
  labels: {app.kubernetes.io/name: neatwalk, app.kubernetes.io/component: coordinator}
spec:
  type: ClusterIP
  selector: {app.kubernetes.io/name: neatwalk, app.kubernetes.io/component: coordinator}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
