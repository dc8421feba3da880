# Workers connect over TLS and trust the CA from the neatwalk-tls Secret.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: neatwalk-worker
  namespace: neatwalk
spec:
  template:
    spec:
      containers:
        - name: worker
          args: ["worker", "--connect", "https://neatwalk-coordinator:50051", "--tls-ca", "/certs/ca.pem", "--threads", "1"]
          volumeMounts:
            - {name: certs, mountPath: /certs, readOnly: true}
      volumes:
        - name: certs
          secret: {secretName: neatwalk-tls, items: [{key: ca.pem, path: ca.pem}]}
