# The neatwalk image: both binaries, a non-root user, /data as a volume.
#
# This Dockerfile copies binaries that cargo built on the host (`cargo build --release`),
# so it needs no toolchain in the image and no registry: the build context is a folder
# holding `coordinator` and `worker` (deploy/test-compose.sh stages one), and the base is
# any glibc Debian as new as the build host's (bookworm here). With internet access,
# `deploy/Dockerfile.source` builds the same image from source instead.
#
#   docker build -f deploy/Dockerfile --build-arg BASE=debian:bookworm-slim -t neatwalk CONTEXT
ARG BASE=debian:bookworm-slim
FROM ${BASE}

# A fixed uid so the volume's owner is the same in every container; no shell tools are
# needed to create it (a minbase rootfs has no useradd).
RUN echo 'neatwalk:x:10001:10001:neatwalk:/data:/usr/sbin/nologin' >> /etc/passwd \
 && echo 'neatwalk:x:10001:' >> /etc/group \
 && mkdir -p /data && chown 10001:10001 /data

COPY coordinator worker /usr/local/bin/

USER 10001:10001
WORKDIR /data
VOLUME ["/data"]
EXPOSE 50051
# `coordinator serve ...` or `worker --connect ...`: compose and k8s give the command.
CMD ["coordinator", "--help"]
