"""`swarm certs DIR`: a certificate authority and one certificate per identity, for mTLS.

Written with `cryptography` (no hand-rolled ASN.1): `ca.pem` (a self-signed CA, the only one
the run trusts), and for each identity (`world`, `robot-0`, ...) `<name>.pem` and `<name>.key`
(EC P-256, mode 0600), common name = the identity, which is what the ACL's
`cert_common_names` subjects match. The world's certificate also names the hosts a client may
reach it as (`localhost`, `127.0.0.1`, `world` for docker-compose, plus any `--host`), since
TLS clients check the server's name. Routers of a mesh (`--routers M`: `router-0` ...) get
certificates too, naming the same hosts and docker-compose's `router` and `edge-router`: a
router is a server to whoever connects to it and a client where it connects to another
(protocol/security.apply_tls gives it both sides). Valid for `days` (default 30).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from pathlib import Path

from hocbf_swarm.protocol.security import identity, router_identity

COMPOSE_ROUTERS = ("router", "edge-router")  # docker-compose.yml's router services, by name


def write_certs(directory: Path, n_robots: int, hosts: list[str] | None = None, days: int = 30,
                n_routers: int = 0) -> list[Path]:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    now = dt.datetime.now(dt.timezone.utc)
    until = now + dt.timedelta(days=days)

    def name(cn: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    def save_key(key, path: Path) -> None:
        data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                 serialization.NoEncryption())
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(data)

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (x509.CertificateBuilder().subject_name(name("hocbf-swarm CA")).issuer_name(name("hocbf-swarm CA"))
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now).not_valid_after(until)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    written = [directory / "ca.pem"]
    written[0].write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    san_hosts = ["localhost", "127.0.0.1", "world", *(hosts or [])]
    routers = [router_identity(k) for k in range(n_routers)]
    for who in [identity(None)] + [identity(i) for i in range(n_robots)] + routers:
        key = ec.generate_private_key(ec.SECP256R1())
        builder = (x509.CertificateBuilder().subject_name(name(who)).issuer_name(ca.subject)
                   .public_key(key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now).not_valid_after(until)
                   .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                         ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False))
        alt: list[x509.GeneralName] = [x509.DNSName(who)]
        if who == "world" or who in routers:
            for host in san_hosts + (list(COMPOSE_ROUTERS) if who in routers else []):
                try:
                    alt.append(x509.IPAddress(ipaddress.ip_address(host)))
                except ValueError:
                    alt.append(x509.DNSName(host))
        builder = builder.add_extension(x509.SubjectAlternativeName(alt), critical=False)
        cert = builder.sign(ca_key, hashes.SHA256())
        (directory / f"{who}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        save_key(key, directory / f"{who}.key")
        written += [directory / f"{who}.pem", directory / f"{who}.key"]
    return written
