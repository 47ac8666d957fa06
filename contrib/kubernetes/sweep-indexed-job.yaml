# An epw sweep as a Kubernetes Indexed Job: completion index K of N runs
# `epw sweep --shard K/N`, writing /out/shard-K on a shared volume; a second
# Job (below) merges them once all have succeeded. Documented, not run here
# (the bench has no cluster): the same commands as contrib/slurm, whose
# merge the gate holds byte for byte to the whole sweep.
#
#   kubectl apply -f contrib/kubernetes/sweep-indexed-job.yaml
#   kubectl wait --for=condition=complete job/epw-sweep --timeout=2h
#   kubectl apply -f - <<< "$(sed -n '/^# --- merge/,$p' contrib/kubernetes/sweep-indexed-job.yaml)"
#
# The image: any with the epw binary and the spec (e.g. built from the
# Debian package: FROM debian:12, apt install ./epwd_*.deb, COPY config/).
apiVersion: batch/v1
kind: Job
metadata:
  name: epw-sweep
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 1
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: registry.example.invalid/epw:0.1.0
          command: ["/bin/sh", "-c"]
          args:
            - exec epw sweep --quiet --spec /config/sweeps/faults.toml
              --shard "${JOB_COMPLETION_INDEX}/4" --out "/out/shard-${JOB_COMPLETION_INDEX}"
          resources:
            requests: { cpu: "1", memory: 512Mi }
          volumeMounts:
            - { name: out, mountPath: /out }
      volumes:
        - name: out
          persistentVolumeClaim: { claimName: epw-sweep-out }
# --- merge (apply once the Job above is complete)
---
apiVersion: batch/v1
kind: Job
metadata:
  name: epw-sweep-merge
spec:
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: registry.example.invalid/epw:0.1.0
          command: ["/bin/sh", "-c"]
          args:
            - exec epw sweep merge --spec /config/sweeps/faults.toml --out /out/merged
              /out/shard-0 /out/shard-1 /out/shard-2 /out/shard-3
          volumeMounts:
            - { name: out, mountPath: /out }
      volumes:
        - name: out
          persistentVolumeClaim: { claimName: epw-sweep-out }
