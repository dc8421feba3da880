# The coordinator serves TLS with the certificate from the neatwalk-tls Secret. Kubelet's
# gRPC probes cannot speak TLS, so the probes open the port instead.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: neatwalk-coordinator
  namespace: neatwalk
spec:
  template:
    spec:
      containers:
        - name: coordinator
          args: ["coordinator", "serve", "--listen", "0.0.0.0:50051", "--data", "/data/store",
                 "--tls-cert", "/certs/server.pem", "--tls-key", "/certs/server.key"]
          readinessProbe:
            $patch: replace
            tcpSocket: {port: 50051}
            periodSeconds: 5
          livenessProbe:
            $patch: replace
            tcpSocket: {port: 50051}
            periodSeconds: 10
            failureThreshold: 6
          volumeMounts:
            - {name: certs, mountPath: /certs, readOnly: true}
      volumes:
        - name: certs
          secret: {secretName: neatwalk-tls}
