# The same campaign as docs/jobs/campaign-slurm.sh as a Kubernetes Indexed Job: 50
# completions, each pod one shard (JOB_COMPLETION_INDEX), its folder on a shared volume.
# Merge afterwards (one more pod, or locally):
#   host-sim campaign merge --out /results/big /results/big-shard-*
apiVersion: batch/v1
kind: Job
metadata:
  name: vf-campaign
spec:
  completionMode: Indexed
  completions: 50
  parallelism: 50
  backoffLimit: 100        # a rerun resumes the shard from its records
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: shard
          image: registry.example.org/vf/host-sim:latest  # host-sim + vf-firmware (vmtest build)
          resources:
            requests: { cpu: "2", memory: 2Gi }
          command: ["/bin/sh", "-c"]
          args:
            - >-
              host-sim campaign
              --seeds 10000..13332 --conditions none,vision,multimodal
              --max-time 90 --report-limits 45
              --shard "${JOB_COMPLETION_INDEX}/50" --jobs 2
              --out "/results/big-shard-${JOB_COMPLETION_INDEX}" --quiet
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim: { claimName: vf-results }
