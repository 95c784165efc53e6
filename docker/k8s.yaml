# Fovea on Kubernetes: stateless replicas behind a Service; the HPA scales on CPU.
# kubectl apply -f docker/k8s.yaml
apiVersion: apps/v1
kind: Deployment
metadata:
  name: fovea
  labels: {app: fovea}
spec:
  replicas: 2
  selector:
    matchLabels: {app: fovea}
  strategy:
    type: RollingUpdate
    rollingUpdate: {maxUnavailable: 0, maxSurge: 1}
  template:
    metadata:
      labels: {app: fovea}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      # On SIGTERM the server keeps serving for FOVEA_DRAIN_DELAY with /readyz at 503 (so the
      # readiness probe below takes the pod out of the Service's endpoints while it still
      # accepts), then stops accepting and finishes what it holds (each job bounded by
      # FOVEA_DEADLINE_MS). The grace period covers both: 15 s + 30 s, plus margin. The delay
      # lives in the server rather than a preStop hook (the image has no shell or sleep).
      # bench/scale_out.py drills this with HAProxy and the same probe timings.
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: fovea
          image: fovea:latest
          imagePullPolicy: IfNotPresent
          args: ["serve"]
          ports:
            - {name: http, containerPort: 8080}
          env:
            - {name: FOVEA_ADDR, value: "0.0.0.0:8080"}
            - {name: FOVEA_WORKERS, value: "2"}
            - {name: FOVEA_QUEUE, value: "8"}
            - {name: FOVEA_DEADLINE_MS, value: "30000"}
            - {name: FOVEA_DRAIN_DELAY, value: "15"}
            - {name: FOVEA_LOG_FORMAT, value: json}
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {cpu: "2", memory: 4Gi}
          # Out of the endpoints after two failed probes: at most 5 s x 2 + 1 s, under the
          # drain delay.
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
            timeoutSeconds: 1
            failureThreshold: 2
            successThreshold: 1
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            initialDelaySeconds: 5
            periodSeconds: 10
            failureThreshold: 3
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
---
apiVersion: v1
kind: Service
metadata:
  name: fovea
  labels: {app: fovea}
spec:
  selector: {app: fovea}
  ports:
    - {name: http, port: 80, targetPort: http}
---
# Voluntary disruptions (node drains, upgrades) keep at least one replica serving.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: fovea
spec:
  minAvailable: 1
  selector:
    matchLabels: {app: fovea}
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: fovea
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: fovea
  minReplicas: 2
  maxReplicas: 20
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 70}
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 120
