# Nightly certification on Kubernetes with KubeRay (https://docs.ray.io/en/latest/cluster/kubernetes/).
# A RayJob starts a Ray cluster from the project's image (see ../Dockerfile), runs
# `rover-harness run` on it as the entrypoint, and tears the cluster down when the job ends.
#
#   docker build -t registry.example.org/rover-harness:0.1.0 . && docker push ...
#   kubectl create secret generic rover-signing-key --from-file=rover.key=keys/rover.key
#   kubectl apply -f deploy/rayjob.yaml
#
# The signing key comes from a Secret, never from the image; runs go to a PersistentVolumeClaim
# named rover-runs. The entrypoint runs on the head pod and joins the cluster it is in (KubeRay
# sets RAY_ADDRESS), so `--executor ray` places one actor per worker CPU across the pods.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: rover-nightly-cert
  labels:
    app.kubernetes.io/name: rover-harness
spec:
  entrypoint: >-
    rover-harness run campaigns/turtlebot_cert.yaml --executor ray --workers 8
    --key /keys/rover.key --out /work/runs/turtlebot_cert/nightly
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 3600
  activeDeadlineSeconds: 7200
  rayClusterSpec:
    rayVersion: "2.61.0"
    headGroupSpec:
      rayStartParams:
        num-cpus: "1"            # the head runs the driver and the verifier
        include-dashboard: "false"
      template:
        spec:
          securityContext: {runAsUser: 1000, runAsGroup: 1000, fsGroup: 1000}
          containers:
            - name: ray-head
              image: registry.example.org/rover-harness:0.1.0
              resources:
                requests: {cpu: "1", memory: 4Gi}
                limits: {cpu: "1", memory: 4Gi}
              volumeMounts:
                - {name: signing-key, mountPath: /keys, readOnly: true}
                - {name: runs, mountPath: /work/runs}
                - {name: dshm, mountPath: /dev/shm}
          volumes:
            - name: signing-key
              secret: {secretName: rover-signing-key, defaultMode: 0400}
            - name: runs
              persistentVolumeClaim: {claimName: rover-runs}
            - name: dshm
              emptyDir: {medium: Memory, sizeLimit: 2Gi}
    workerGroupSpecs:
      - groupName: rollouts
        replicas: 4
        minReplicas: 1
        maxReplicas: 8
        rayStartParams:
          num-cpus: "2"
        template:
          spec:
            securityContext: {runAsUser: 1000, runAsGroup: 1000}
            containers:
              - name: ray-worker
                image: registry.example.org/rover-harness:0.1.0
                resources:
                  requests: {cpu: "2", memory: 4Gi}
                  limits: {cpu: "2", memory: 4Gi}
                volumeMounts:
                  - {name: dshm, mountPath: /dev/shm}
            volumes:
              - name: dshm
                emptyDir: {medium: Memory, sizeLimit: 2Gi}
      # A robot is a Ray custom resource on the pod (or node) wired to it: one actor per
      # robot lands there. Scale this group to the robots you have, one pod per robot.
      - groupName: robot-tb3-1
        replicas: 0
        minReplicas: 0
        maxReplicas: 1
        rayStartParams:
          num-cpus: "1"
          resources: '"{\"robot:tb3_1\": 1}"'
        template:
          spec:
            hostNetwork: true      # DDS discovery needs the robot's network (or use Zenoh)
            containers:
              - name: ray-worker
                image: registry.example.org/rover-harness:0.1.0
                resources:
                  requests: {cpu: "1", memory: 2Gi}
                  limits: {cpu: "1", memory: 2Gi}
