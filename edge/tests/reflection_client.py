"""A stock gRPC client against the edge: lists the services by reflection,
then calls clickbait.v1.Edge/Status with message types built from the
descriptors the server sent (no generated code). Prints one JSON object.

Usage: grpc_reflection.py HOST:PORT
"""

import json
import sys

import grpc
from google.protobuf import descriptor_pool, message_factory
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import (
    ProtoReflectionDescriptorDatabase,
)


def main(target):
    channel = grpc.insecure_channel(target)
    grpc.channel_ready_future(channel).result(timeout=30)
    database = ProtoReflectionDescriptorDatabase(channel)
    services = sorted(database.get_services())
    pool = descriptor_pool.DescriptorPool(database)
    method = pool.FindServiceByName("clickbait.v1.Edge").FindMethodByName("Status")
    request = message_factory.GetMessageClass(method.input_type)
    reply = message_factory.GetMessageClass(method.output_type)
    status = channel.unary_unary(
        "/clickbait.v1.Edge/Status",
        request_serializer=request.SerializeToString,
        response_deserializer=reply.FromString,
    )(request(), timeout=30)
    print(json.dumps({"services": services, "name": status.name, "model": status.model}))


if __name__ == "__main__":
    main(sys.argv[1])
