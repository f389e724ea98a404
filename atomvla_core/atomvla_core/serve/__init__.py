"""A policy behind a socket in openpi's websocket protocol (`atomvla serve`), and a client for it.

protocol.py  msgpack + numpy frames, observation keys (openpi LIBERO and R1 Lite), RequestError
server.py    PolicyServer (websockets' sync server), checkpoint_server()
client.py    RemotePolicy: predict_chunk() over the socket (any openpi-protocol server)
"""
