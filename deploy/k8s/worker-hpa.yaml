# More workers while experiments keep them busy, down to one when idle.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: neatwalk-worker
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: neatwalk-worker
  minReplicas: 1
  maxReplicas: 32
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 70}
